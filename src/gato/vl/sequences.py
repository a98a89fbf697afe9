"""TokenSequences for text documents and vision-language pairs (paper §3.2, §2.3; fields as ``docs/design.md``).

* Text document: its SentencePiece ids then EOS; every token is a loss target and shares the observation
  position ``SHARED_POSITION`` (appendix C.3); ``timestep`` is -1 (not agent data).
* (image, text) pair: the image's 16x16 patches in raster order (``kind`` image, id 0, observation positions
  ``0 .. m-1`` within the pair, patch row / column intervals from
  :func:`~gato.tokenizers.images.patch_intervals`, no loss: images are not predicted, §2.2), then text
  tokens at ``SHARED_POSITION``: for captioning the caption and EOS, all loss targets; for VQA the question
  (context, no loss) then the answer and EOS (loss targets).
* Training sequence: "we sample five (image, text) pairs, tokenize them, concatenate, and then pad or randomly
  crop to the required training sequence length" (§3.2). :func:`load_image_text_task` groups a split's
  examples into random 5-pair sequences once, choosing one reference caption per pair, and registers them with
  the sampler as data format ``"image-text"`` (:mod:`gato.data.formats`); windows start at pair boundaries.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from gato.data.formats import DataFormat, TaskData, register_format
from gato.tokenizers.constants import KIND_IMAGE, KIND_TEXT, MAX_OBS_POSITION, SHARED_POSITION
from gato.tokenizers.images import patch_intervals, patchify_uint8, to_rgb
from gato.tokenizers.sequence import TokenSequence
from gato.vl.store import Document, ImageTextExample, read_examples

PAIRS_PER_SEQUENCE = 5


# ---- building blocks ---------------------------------------------------------------------------------------
def text_tokens(ids, *, loss: bool) -> TokenSequence:
    """Text ids at ``SHARED_POSITION``, ``timestep`` -1."""
    return TokenSequence.from_tokens(np.asarray(ids, np.int32), kind=KIND_TEXT, loss=loss)


@functools.lru_cache(maxsize=64)
def _intervals(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = patch_intervals(h, w)
    rows, cols = rows.astype(np.int16), cols.astype(np.int16)
    rows.flags.writeable = cols.flags.writeable = False  # shared between sequences: never modified in place
    return rows, cols


def image_tokens(image: np.ndarray) -> TokenSequence:
    """One image as m patch tokens: obs positions 0..m-1, no loss, patch intervals (padding per images.py)."""
    img = np.asarray(image)
    if img.ndim != 3 or img.dtype != np.uint8:
        raise ValueError(f"image must be HxWxC uint8, got shape {img.shape} dtype {img.dtype}")
    patches = patchify_uint8(to_rgb(img)[None])[0]
    m = patches.shape[0]
    if m > MAX_OBS_POSITION:
        raise ValueError(f"image {img.shape[:2]} has {m} patches, more than the {MAX_OBS_POSITION} obs positions")
    rows, cols = _intervals(img.shape[0], img.shape[1])
    return TokenSequence(
        tokens=np.zeros(m, np.int32),
        kind=np.full(m, KIND_IMAGE, np.uint8),
        is_action=np.zeros(m, bool),
        loss_mask=np.zeros(m, bool),
        obs_pos=np.arange(m, dtype=np.int16),
        timestep=np.full(m, -1, np.int32),
        patch_rows=rows,
        patch_cols=cols,
        patch_index=np.arange(m, dtype=np.int32),
        patches=patches,
    )


def pair_sequence(image: np.ndarray, context_ids, target_ids) -> TokenSequence:
    """Image patches, then ``context_ids`` (no loss, e.g. a question), then ``target_ids`` (loss). Built in
    one pass: equal to ``concat([image_tokens(image), text_tokens(context, loss=False), text_tokens(target,
    loss=True)])``."""
    img = image_tokens(image)
    ctx, tgt = np.asarray(context_ids, np.int32), np.asarray(target_ids, np.int32)
    m, c = len(img), len(ctx)
    n = m + c + len(tgt)
    tokens = np.zeros(n, np.int32)
    tokens[m : m + c], tokens[m + c :] = ctx, tgt
    kind = np.full(n, KIND_TEXT, np.uint8)
    kind[:m] = KIND_IMAGE
    loss = np.zeros(n, bool)
    loss[m + c :] = True
    obs_pos = np.full(n, SHARED_POSITION, np.int16)
    obs_pos[:m] = img.obs_pos
    rows, cols = np.zeros((n, 2), np.int16), np.zeros((n, 2), np.int16)
    rows[:, 1] = cols[:, 1] = 1
    rows[:m], cols[:m] = img.patch_rows, img.patch_cols
    patch_index = np.full(n, -1, np.int32)
    patch_index[:m] = img.patch_index
    return TokenSequence(
        tokens=tokens,
        kind=kind,
        is_action=np.zeros(n, bool),
        loss_mask=loss,
        obs_pos=obs_pos,
        timestep=np.full(n, -1, np.int32),
        patch_rows=rows,
        patch_cols=cols,
        patch_index=patch_index,
        patches=img.patches,
    )


def _eos(tokenizer) -> np.ndarray:
    return np.asarray([tokenizer.eos_id], np.int64)


def caption_pair(tokenizer, image: np.ndarray, caption: str) -> TokenSequence:
    return pair_sequence(image, [], np.concatenate([tokenizer.encode(caption), _eos(tokenizer)]))


def vqa_pair(tokenizer, image: np.ndarray, question: str, answer: str) -> TokenSequence:
    """Question tokens are context; the answer (encoded separately, so its first piece starts a word) and
    EOS are the targets."""
    return pair_sequence(image, tokenizer.encode(question), np.concatenate([tokenizer.encode(answer), _eos(tokenizer)]))


def example_pair(tokenizer, ex: ImageTextExample, rng: np.random.Generator | None = None) -> TokenSequence:
    """Pair of an example: VQA when it has a question, else captioning; one reference (or answer) chosen
    uniformly by ``rng`` (the first when ``rng`` is None)."""
    texts = ex.answers if ex.question else ex.captions
    text = texts[int(rng.integers(len(texts)))] if rng is not None and len(texts) > 1 else texts[0]
    if ex.question:
        return vqa_pair(tokenizer, ex.image, ex.question, text)
    return caption_pair(tokenizer, ex.image, text)


def vl_sequence(tokenizer, examples: Sequence[ImageTextExample], rng: np.random.Generator | None = None):
    """Concatenated pairs of ``examples`` and the offsets where each pair starts."""
    pairs = [example_pair(tokenizer, ex, rng) for ex in examples]
    starts = np.cumsum([0] + [len(p) for p in pairs[:-1]]).astype(np.int64)
    return TokenSequence.concat(pairs), starts


def text_document_sequence(tokenizer, text: str) -> TokenSequence:
    """A document's ids then EOS, every token a loss target (matches ``gato.data.formats``' text format)."""
    return text_tokens(np.concatenate([tokenizer.encode(text), _eos(tokenizer)]), loss=True)


# ---- sampler format ----------------------------------------------------------------------------------------
def group_indices(n: int, pairs: int, rng: np.random.Generator) -> list[np.ndarray]:
    """A random partition of ``range(n)`` into groups of ``pairs`` (the last may be shorter)."""
    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    order = rng.permutation(n)
    return [order[i : i + pairs] for i in range(0, n, pairs)]


def load_image_text_task(
    task_dir,
    card: dict,
    text_tokenizer,
    *,
    split: str = "train",
    pairs: int = PAIRS_PER_SEQUENCE,
    seed: int = 0,
    groupings: int = 1,
) -> TaskData:
    """Examples of ``split`` as 5-pair TokenSequences (module docstring). ``groupings`` > 1 repeats the
    random grouping with fresh partners and reference choices (more variety, ``groupings`` x the memory)."""
    if text_tokenizer is None:
        raise ValueError(f"{task_dir}: an image-text dataset needs a text tokenizer")
    examples = read_examples(task_dir, split)
    if not examples:
        raise ValueError(f"{task_dir}: split {split!r} has no examples")
    rng = np.random.default_rng([seed, groupings])
    seqs, starts = [], []
    for _ in range(groupings):
        for idx in group_indices(len(examples), pairs, rng):
            s, st = vl_sequence(text_tokenizer, [examples[i] for i in idx], rng)
            seqs.append(s)
            starts.append(st)
    return TaskData(card["task"], card["domain"], seqs, starts, False, None, [])


def image_text_texts(task_dir, card: dict) -> list[str]:
    """Training-split text (captions, questions, answers) for SentencePiece coverage."""
    import pyarrow.parquet as pq

    from gato.vl.store import split_paths

    out: list[str] = []
    for path in split_paths(task_dir, "train"):
        t = pq.read_table(path, columns=["captions", "question", "answers"]).to_pydict()
        for caps, q, ans in zip(t["captions"], t["question"], t["answers"]):
            out += [*caps, *([q] if q else []), *ans]
    return out


def image_text_format(*, pairs: int = PAIRS_PER_SEQUENCE, seed: int = 0, groupings: int = 1) -> DataFormat:
    load = functools.partial(load_image_text_task, split="train", pairs=pairs, seed=seed, groupings=groupings)
    return DataFormat(texts=image_text_texts, load=lambda d, c, tok: load(Path(d), c, tok))


register_format("image-text", image_text_format())


# ---- evaluation inputs -------------------------------------------------------------------------------------
def caption_prompt(
    tokenizer, image: np.ndarray, question: str | None = None, context: Sequence[ImageTextExample] = ()
) -> TokenSequence:
    """Input for generating a caption (or, with ``question``, an answer): optional solved ``context`` pairs,
    then the image patches and the question tokens. The model continues with text until EOS."""
    parts = [example_pair(tokenizer, ex) for ex in context]
    parts += [image_tokens(image), text_tokens(tokenizer.encode(question) if question else [], loss=False)]
    return TokenSequence.concat(parts)


def heldout_text_windows(tokenizer, docs: Sequence[Document], seq_len: int) -> tuple[list[TokenSequence], int]:
    """Evaluation windows scoring every token of every document exactly once, and the documents' UTF-8 bytes.

    Each document becomes ``[EOS] ids [EOS]`` (the leading EOS is context, as in the training stream where
    a document follows the previous one's EOS). Windows of ``seq_len`` tokens overlap by one token; the
    first token of a window is context only (``loss_mask`` False), so summing the NLL of loss tokens gives
    the NLL of all ``ids`` and the final EOS (for :func:`gato.vl.metrics.text_metrics`)."""
    if seq_len < 2:
        raise ValueError(f"seq_len must be >= 2, got {seq_len}")
    out, n_bytes = [], 0
    for d in docs:
        ids = np.concatenate([_eos(tokenizer), tokenizer.encode(d.text), _eos(tokenizer)])
        n_bytes += d.n_bytes
        for a in range(0, len(ids) - 1, seq_len - 1):
            w = text_tokens(ids[a : a + seq_len], loss=True)
            w.loss_mask[0] = False
            out.append(w)
    return out, n_bytes
