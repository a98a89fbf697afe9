"""Building blocks of the deployment context (paper §2.4): prompts cut at timestep boundaries, per-step
observation tokenization for many environments at once, action tokens as context, and the per-row
bookkeeping of batched logits and observations. The left-padded model batches, which text generation
shares, live in :mod:`gato.inference.batch` (re-exported here).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from gato.inference.batch import left_padded_batch, padding, token_batch  # noqa: F401 (re-exported)
from gato.tokenizers.sequence import TokenSequence
from gato.tokenizers.spec import TimestepSpec, flatten_dict


@dataclass
class TaskContext:
    """What a row needs to act in one task: its spec, its prompt (None: no prompt), text tokenizer, and how many
    past timesteps of the episode its context keeps (None: as many as the context window holds)."""

    spec: TimestepSpec
    prompt: TokenSequence | None = None
    text_tokenizer: object = None
    history_steps: int | None = None


def timestep_units(seq: TokenSequence) -> list[TokenSequence]:
    """Split a sequence into runs of equal ``timestep`` (whole timesteps of an episode)."""
    ts = seq.timestep
    if len(ts) == 0:
        return []
    cuts = np.flatnonzero(ts[1:] != ts[:-1]) + 1
    bounds = [0, *cuts.tolist(), len(ts)]
    return [seq[a:b] for a, b in zip(bounds[:-1], bounds[1:])]


def make_prompt(seq: TokenSequence, max_tokens: int, *, where: str = "start", size=len) -> TokenSequence:
    """The first (``where='start'``, the paper's deployment default, §2.4) or last (``'end'``, the
    goal-conditioning prompts of §2.3) whole timesteps of a demonstration that fit in ``max_tokens``, a
    timestep's tokens counted by ``size`` (``trunk_tokens`` for a ``config.summary_only`` model)."""
    if where not in ("start", "end"):
        raise ValueError(f"prompt 'where' must be 'start' or 'end', got {where!r}")
    if max_tokens < 0:
        raise ValueError(f"max_tokens must be >= 0, got {max_tokens}")
    units = timestep_units(seq)
    if where == "end":
        units = units[::-1]
    kept, total = [], 0
    for u in units:
        if total + size(u) > max_tokens:
            break
        kept.append(u)
        total += size(u)
    if where == "end":
        kept = kept[::-1]
    out = TokenSequence.concat(kept) if kept else TokenSequence.empty()
    if len(out):
        out = out.with_timestep_offset(-int(out.timestep[out.timestep >= 0].min()))
    return out


def stack_observations(spec: TimestepSpec, observations: list):
    """Observations (one per step or environment) -> what :meth:`TimestepSpec.tokenize_episode` takes: one
    stacked array per field (a list of strings for text fields), or one array for a non-Dict space."""
    flats = [flatten_dict(o) for o in observations]
    stacked = {}
    for f in spec.obs_fields:
        missing = [i for i, fl in enumerate(flats) if f.key not in fl]
        if missing:
            got = sorted(k or "<root>" for k in flats[missing[0]])
            raise ValueError(f"observation {missing[0]}: field {f.key or '<root>'!r} missing; got keys {got}")
        vals = [fl[f.key] for fl in flats]
        stacked[f.key] = [str(v) for v in vals] if f.kind == "text" else np.stack([np.asarray(v) for v in vals])
    return stacked if list(stacked) != [""] else stacked[""]


def tokenize_observations(
    spec: TimestepSpec, observations: list, text_tokenizer=None, *, timesteps=None
) -> list[TokenSequence]:
    """One observation per environment -> one ``obs fields + '|'`` sequence each, tokenized in one
    vectorized :meth:`TimestepSpec.tokenize_episode` call (the environments play the role of time).
    ``timesteps[i]``: environment ``i``'s timestep in its episode (default ``i``)."""
    if not observations:
        return []
    seq = spec.tokenize_episode(stack_observations(spec, observations), None, text_tokenizer=text_tokenizer)
    env = seq.timestep  # (N,) the environment of each token, 0..n-1 in order
    ends = np.cumsum(np.bincount(env, minlength=len(observations))).tolist()
    if timesteps is not None:
        seq.timestep = np.asarray(timesteps, np.int32)[env]
    return [seq[a:b] for a, b in zip([0, *ends[:-1]], ends)]


def action_sequence(spec: TimestepSpec, tokens, *, timestep: int = -1) -> TokenSequence:
    """Action ids (A,) (or a prefix while sampling) as context tokens with their fields' kinds, ``is_action``
    and ``loss_mask`` set."""
    tok = np.asarray(tokens, np.int64).reshape(-1)
    seq = TokenSequence.from_tokens(tok, kind=0, loss=True, is_action=True)
    kinds = spec.action_kinds()
    if len(tok) > len(kinds):
        raise ValueError(f"{len(tok)} action tokens for an action of {len(kinds)}")
    seq.kind[:] = kinds[: len(tok)]  # a prefix of the action while it is being sampled
    seq.timestep[:] = timestep
    return seq


def action_sequences(spec: TimestepSpec, tokens, timesteps) -> list[TokenSequence]:
    """Whole actions (G, A) of G rows at their ``timesteps`` (G,) -> G sequences, as :func:`action_sequence`
    gives one by one, built in one vectorized call."""
    tok = np.asarray(tokens, np.int64)
    g, a = tok.shape
    kinds = spec.action_kinds()
    if a != len(kinds):
        raise ValueError(f"{a} action tokens for an action of {len(kinds)}")
    seq = TokenSequence.from_tokens(tok.reshape(-1), kind=0, loss=True, is_action=True)
    seq.kind[:] = np.tile(kinds, g)
    seq.timestep[:] = np.repeat(np.asarray(timesteps, np.int32), a)
    return [seq[i * a : (i + 1) * a] for i in range(g)]


def split_targets(logits, order, counts, width: int, n_rows: int) -> torch.Tensor:
    """(N, V) logits of ``logits='targets'`` (row-major, ``counts[i]`` for row ``order[i]``)
    -> (n_rows, width, V)."""
    res = torch.zeros(n_rows, width, logits.shape[-1])
    i = 0
    for r, k in zip(order, counts):
        res[r, :k] = logits[i : i + k]
        i += k
    return res


def index_tree(tree, i: int):
    """Row ``i`` of a batched (nested dict of) array(s)."""
    if isinstance(tree, dict):
        return {k: index_tree(v, i) for k, v in tree.items()}
    return tree[i]


def stack_trees(trees: list):
    """Per-row (nested dicts of) arrays -> one batched structure with a leading row dimension."""
    if isinstance(trees[0], dict):
        return {k: stack_trees([t[k] for t in trees]) for k in trees[0]}
    return np.stack([np.asarray(t) for t in trees])
