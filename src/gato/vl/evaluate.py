"""Held-out evaluation of a checkpoint on the text and vision-language tasks (paper §3.2, §4.2).

* ``text`` tasks (card format ``"text"``): negative log-likelihood of held-out documents under the model's
  full output distribution, as perplexity per token and bits per UTF-8 byte
  (:func:`gato.vl.metrics.text_metrics`). Windows come from :func:`gato.vl.sequences.heldout_text_windows`,
  which scores every token exactly once; at most ``max_examples`` windows per task are scored: documents are
  taken whole in a seeded random order, and the document that would overflow the budget is cut to a prefix
  at a line break, its final EOS then not scored (the document does not end there), so the byte count stays
  exact. Batched forwards with ``logits='targets'``.
* captioning tasks (``image-text``, kind ``captions``): greedy captions (``temperature=0``; sampled with
  per-example seeds otherwise) of up to ``max_examples`` held-out images, zero-shot (image patches, then the
  model's text until EOS, the first pair of a training sequence), scored against all references: exact
  match, corpus BLEU-1..4 and CIDEr-D (:func:`gato.vl.metrics.caption_metrics`).
* VQA tasks (kind ``vqa``): answers generated after the image and the question; VQA accuracy.

``evaluate_vl`` returns a JSON-able dict keyed by task id; examples are a seeded random subset of the
held-out split (``seed``), so two checkpoints evaluated with the same arguments see the same examples.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from gato.vl.generate import Generator, as_generator, generate_text

CAPTION_TOKENS = 48
"""Default generation budget for a caption (the synthetic captions have at most ~25 tokens)."""
ANSWER_TOKENS = 8
"""Default generation budget for a VQA answer."""


def vl_task_dirs(paths) -> list[tuple[Path, dict]]:
    """``(task dir, card)`` of the text / image-text task directories among ``paths`` (task dirs or their
    parents; agent-episode directories are skipped). Raises ``ValueError`` when there are none."""
    from gato.data.store import find_task_dirs, read_card

    if isinstance(paths, str | Path):
        paths = [paths]
    out = [(d, c) for d in find_task_dirs(paths) if (c := read_card(d)).get("format") in ("text", "image-text")]
    if not out:
        raise ValueError(f"no text or image-text task directories among {[str(p) for p in paths]}")
    return out


# ---- text ----------------------------------------------------------------------------------------------------
def _prefix(text: str, tokenizer, max_ids: int) -> str:
    """A prefix of ``text`` ending before a line break that encodes to at most ``max_ids`` ids ('' if none):
    the cut moves back in proportion to the excess, so few re-encodings are needed."""
    end = len(text)
    while max_ids > 0:
        cut = text.rfind("\n", 0, end)  # a line break strictly before ``end``
        if cut <= 0:
            break
        n = len(tokenizer.encode(text[:cut]))
        if n <= max_ids:
            return text[:cut]
        end = min(cut, int(cut * max_ids / n) + 1)
    return ""


def text_windows(tokenizer, docs, seq_len: int, max_windows: int, seed: int = 0):
    """Scoring windows of a seeded subset of ``docs`` (module docstring): ``(windows, n_bytes, info)``."""
    from gato.vl.sequences import heldout_text_windows
    from gato.vl.store import Document

    if max_windows < 1:
        raise ValueError(f"max_examples must be >= 1, got {max_windows}")
    windows, n_bytes, n_docs, truncated = [], 0, 0, False
    for i in np.random.default_rng(seed).permutation(len(docs)):
        d, room = docs[int(i)], max_windows - len(windows)
        if room <= 0:
            break
        ws, b = heldout_text_windows(tokenizer, [d], seq_len)
        if len(ws) > room:  # cut to a prefix whose ids (+ the unscored EOS) fit the remaining windows
            text = _prefix(d.text, tokenizer, room * (seq_len - 1) - 1)
            if not text:
                continue  # no line break early enough: a shorter document may still fit
            ws, b = heldout_text_windows(tokenizer, [Document(d.doc_id, d.title, text)], seq_len)
            ws[-1].loss_mask[-1] = False  # the EOS after a cut is not the document's end
            truncated = True
        windows += ws
        n_bytes += b
        n_docs += 1
    return windows, n_bytes, {"documents": n_docs, "truncated": truncated}


@torch.inference_mode()
def windows_nll(model, windows, seq_len: int, batch_size: int = 8) -> tuple[float, int]:
    """Summed NLL (nats, float64) and count of the loss tokens of ``windows`` (batched, padding at the end)."""
    from gato.tokenizers.sequence import collate

    device = next(model.parameters()).device
    nll, n = 0.0, 0
    for a in range(0, len(windows), batch_size):
        batch = collate(windows[a : a + batch_size], seq_len, train=False)
        batch = {k: v.to(device) for k, v in batch.items()}
        out = model(batch, logits="targets")
        nll += float(out.token_loss.double().sum())
        n += int(out.num_targets)
    return nll, n


def evaluate_text_task(
    gen: Generator, task_dir, *, max_examples: int, seed: int, seq_len: int, batch_size: int = 8
) -> dict:
    from gato.vl.metrics import text_metrics
    from gato.vl.store import read_documents

    docs = read_documents(task_dir, "heldout")
    if not docs:
        raise ValueError(f"{task_dir}: no held-out documents")
    windows, n_bytes, info = text_windows(gen.tokenizer, docs, seq_len, max_examples, seed)
    if not windows:
        raise ValueError(f"{task_dir}: no held-out text fits {max_examples} windows of {seq_len} tokens")
    nll, n_tok = windows_nll(gen.model, windows, seq_len, batch_size)
    return {"kind": "text", **text_metrics(nll, n_tok, n_bytes), "n": len(windows), "seq_len": seq_len, **info}


# ---- vision-language -------------------------------------------------------------------------------------------
def _heldout_subset(task_dir, max_examples: int, seed: int):
    from gato.vl.store import read_examples

    exs = read_examples(task_dir, "heldout")
    if not exs:
        raise ValueError(f"{task_dir}: no held-out examples")
    if max_examples < 1:
        raise ValueError(f"max_examples must be >= 1, got {max_examples}")
    order = np.random.default_rng(seed).permutation(len(exs))[:max_examples]
    return [exs[int(i)] for i in order]


def evaluate_image_text_task(
    gen: Generator,
    task_dir,
    card: dict,
    *,
    max_examples: int,
    seed: int,
    temperature: float = 0.0,
    max_new_tokens: int | None = None,
    batch_size: int = 32,
    n_samples: int = 3,
) -> dict:
    from gato.vl.metrics import caption_metrics, vqa_accuracy
    from gato.vl.sequences import caption_prompt

    kind = card.get("kind")
    if kind not in ("captions", "vqa"):
        raise ValueError(f"{task_dir}: card kind {kind!r} is neither 'captions' nor 'vqa'")
    exs = _heldout_subset(task_dir, max_examples, seed)
    vqa = kind == "vqa"
    prompts = [caption_prompt(gen.tokenizer, e.image, e.question if vqa else None) for e in exs]
    budget = max_new_tokens or (ANSWER_TOKENS if vqa else CAPTION_TOKENS)
    texts = generate_text(
        gen,
        prompts,
        max_new_tokens=budget,
        temperature=temperature,
        seed=seed if temperature > 0 else None,
        batch_size=batch_size,
    )
    refs = [e.answers if vqa else e.captions for e in exs]
    if vqa:
        metrics = {"vqa_accuracy": vqa_accuracy(texts, refs), "n": len(exs)}
    else:
        metrics = caption_metrics(texts, refs)
    samples = [
        {
            "example_id": int(e.example_id),
            **({"question": e.question} if vqa else {}),
            "generated": t,
            "references": list(r),
        }
        for e, t, r in zip(exs[:n_samples], texts, refs)
    ]
    return {"kind": kind, **metrics, "empty_outputs": int(sum(not t for t in texts)), "samples": samples}


def evaluate_vl(
    checkpoint_or_model,
    task_dirs,
    *,
    max_examples: int = 200,
    seed: int = 0,
    temperature: float = 0.0,
    tokenizer=None,
    seq_len: int | None = None,
    batch_size: int = 32,
    max_new_tokens: int | None = None,
    device: str = "cpu",
    n_samples: int = 3,
) -> dict:
    """Evaluate a checkpoint (path, run directory, :class:`~gato.vl.generate.Generator` or ``GatoModel`` with
    ``tokenizer``) on the held-out splits of the text / image-text tasks in ``task_dirs`` (module docstring).

    ``max_examples``: windows (text) or examples (captions, VQA) per task. ``seq_len``: text window length
    (default: the checkpoint's training ``seq_len``, else 1024). ``max_new_tokens``: generation budget (default
    48 for captions, 8 for answers). Returns ``{task id: {"kind", metrics..., "n", "seconds", ...}}``;
    captioning and VQA entries hold ``n_samples`` generated samples with their references."""
    gen = as_generator(checkpoint_or_model, tokenizer=tokenizer, device=device)
    if temperature < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    L = int(seq_len or gen.max_context)
    results: dict = {}
    for d, card in vl_task_dirs(task_dirs):
        t0 = time.perf_counter()
        if card["format"] == "text":
            r = evaluate_text_task(
                gen, d, max_examples=max_examples, seed=seed, seq_len=L, batch_size=max(1, batch_size // 4)
            )
        else:
            kw = dict(temperature=temperature, max_new_tokens=max_new_tokens, batch_size=batch_size)
            r = evaluate_image_text_task(gen, d, card, max_examples=max_examples, seed=seed, n_samples=n_samples, **kw)
        r["seconds"] = round(time.perf_counter() - t0, 3)
        bad = [k for k, v in r.items() if isinstance(v, float) and not math.isfinite(v)]
        if bad:
            raise FloatingPointError(f"{card['task']}: non-finite metrics {bad}")
        results[card["task"]] = r
    return results
