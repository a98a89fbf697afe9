"""Text samples for the demo report, in the manner of the paper's §4.2 figures (captions of the first held-out
images sampled at temperature 0.9 "without cherry-picking", and a short chat with a dialogue prompt).

:func:`demo_samples` returns markdown-ready strings per section: ``"captions"`` (the first held-out images of
a captioning task, generated caption and first reference), ``"vqa"`` (greedy answers to the first held-out
questions, with the reference answer) and ``"chat"`` (two turns of one :class:`~gato.vl.generate.Dialogue`,
so the second reply sees the first exchange). A section is absent when ``data_dir`` has no task for it.
Sampling uses per-item seeds derived from ``seed`` (distinct per section), so a report is reproducible.
"""

from __future__ import annotations

import re
from pathlib import Path

from gato.vl.generate import DEFAULT_PREAMBLE, Dialogue, as_generator, generate_text

CHAT_MESSAGES = ("Hello Gato, what can you do?", "Can you tell me something about the sea?")
CAPTION_TASKS = ("vision/captions-synthetic", "vision/coco-captions", "vision/babyai-frames")
"""Preferred captioning tasks, in order (else the first captioning task found)."""
CHAT_SEED_OFFSET = 1_000_003
"""Chat replies draw from other seeds than the captions (else a context-blind model repeats the same draws)."""
_MD = re.compile(r"([\\`*_\[\]<>|#])")


def md_escape(text: str) -> str:
    """``text`` with markdown's inline special characters escaped (one line)."""
    return _MD.sub(r"\\\1", " ".join(str(text).split()))


def _pick(tasks: list[tuple[Path, dict]], kind: str, preferred: tuple[str, ...] = ()) -> tuple[Path, dict] | None:
    found = [(d, c) for d, c in tasks if c.get("format") == "image-text" and c.get("kind") == kind]
    for task in preferred:
        for d, c in found:
            if c["task"] == task:
                return d, c
    return found[0] if found else None


def _quote(text: str) -> str:
    return f"*{md_escape(text)}*" if text.strip() else "*(empty)*"


def demo_samples(
    run_dir,
    data_dir,
    seed: int = 0,
    *,
    n_captions: int = 3,
    n_vqa: int = 3,
    temperature: float = 0.9,
    tokenizer=None,
    chat_messages=CHAT_MESSAGES,
) -> dict[str, list[str]]:
    """Generated samples of the checkpoint in ``run_dir`` (a run or checkpoint directory, or a Generator) on
    the tasks under ``data_dir`` (module docstring)."""
    from gato.vl.evaluate import vl_task_dirs
    from gato.vl.sequences import caption_prompt
    from gato.vl.store import read_examples

    gen = as_generator(run_dir, tokenizer=tokenizer)
    try:
        tasks = vl_task_dirs([data_dir])
    except ValueError:
        tasks = []
    out: dict[str, list[str]] = {}
    picked = _pick(tasks, "captions", CAPTION_TASKS)
    if picked is not None and n_captions > 0:
        d, card = picked
        exs = read_examples(d, "heldout")[:n_captions]
        texts = generate_text(
            gen,
            [caption_prompt(gen.tokenizer, e.image) for e in exs],
            temperature=temperature,
            seed=seed,
            max_new_tokens=48,
        )
        out["captions"] = [
            f"`{card['task']}` held-out #{e.example_id}: {_quote(t)} (reference: {md_escape(e.captions[0])})"
            for e, t in zip(exs, texts)
        ]
    picked = _pick(tasks, "vqa")
    if picked is not None and n_vqa > 0:
        d, card = picked
        exs = read_examples(d, "heldout")[:n_vqa]
        prompts = [caption_prompt(gen.tokenizer, e.image, e.question) for e in exs]
        texts = generate_text(gen, prompts, temperature=0.0, max_new_tokens=8)
        out["vqa"] = [
            f"`{card['task']}` held-out #{e.example_id}: {md_escape(e.question)} → {_quote(t)} "
            f"(reference: {md_escape(e.answers[0])})"
            for e, t in zip(exs, texts)
        ]
    if chat_messages:
        dialogue = Dialogue(
            gen,
            DEFAULT_PREAMBLE,
            max_tokens=min(48, gen.max_context // 4),
            temperature=temperature,
            seed=seed + CHAT_SEED_OFFSET,
        )
        out["chat"] = [f"**User:** {md_escape(m)} **Gato:** {_quote(dialogue.reply(m))}" for m in chat_messages]
    return out
