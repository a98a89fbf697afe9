"""Environment seed ranges: evaluation episodes never replay the initial states that collection trained on.

``gato collect --seed BASE`` (default 0) resets expert episode ``i`` with ``BASE + i`` and random-policy
episode ``j`` with ``BASE + 1_000_000_000 + j`` (:data:`gato.data.collect.RANDOM_SEED_OFFSET`). Evaluation
(``gato eval``, the fine-tuning and scaling evaluations) starts at :data:`EVAL_SEED_BASE` unless told
otherwise: episode ``i`` of a task uses ``EVAL_SEED_BASE + i`` and its random / expert reference rollouts
``EVAL_SEED_BASE + 1_000_000 + i`` (:data:`gato.evaluate.runner.REFERENCE_SEED_OFFSET`). Every one of them
stays below ``2**31 - 1`` (inside int32, which every environment's seeding accepts) for up to ~10^8 episodes.
"""

from __future__ import annotations

EVAL_SEED_BASE = 2_000_000_000
"""Default first evaluation seed: above every default collection seed (``0 + i`` and ``1_000_000_000 + j``)."""


def collection_overlap(seed: int, episodes: int, card: dict) -> str | None:
    """A warning when evaluation seeds ``seed .. seed + episodes - 1`` meet the expert episodes' seeds of a
    dataset card: ``card["seeds"]["base"] + i`` for ``i`` below its stored plus failed episode count (failed
    indices leave gaps), at least the base itself; else None."""
    base = (card.get("seeds") or {}).get("base")
    if not isinstance(base, int):
        return None
    failures = card.get("failures")
    n = int(card.get("episodes") or 0) + int(failures.get("count", 0) if isinstance(failures, dict) else 0)
    if seed < base + max(n, 1) and base < seed + episodes:
        return (
            f"warning: evaluation seeds {seed} + i meet the collection seeds of {card.get('task', 'this task')} "
            f"(collected with --seed {base}: expert episode i used {base} + i), so evaluation replays the training "
            f"episodes' initial states; leave the evaluation seed at its default {EVAL_SEED_BASE} to avoid that"
        )
    return None
