"""Evaluation metrics for the text and vision-language data (paper §3.2, §4.2 "Text samples").

* Text: perplexity and bits per byte from summed token negative log-likelihoods (nats) and UTF-8 byte
  counts: ``bits/byte = sum NLL / ln 2 / sum bytes`` (tokenizer-independent, comparable across vocabularies).
* Captions: exact match, corpus BLEU-1..4 (Papineni et al. 2002) and CIDEr-D (Vedantam et al. 2015), both
  computed exactly as the COCO caption evaluation code (``pycocoevalcap`` 1.2) does on the same tokens:
  BLEU clips n-gram counts by the maximum count in any reference, uses the reference length closest to the
  candidate's (ties -> the shorter) and a corpus-level brevity penalty; CIDEr-D weights n-grams (n = 1..4) by
  TF-IDF with document frequencies over the evaluated set's references, clips candidate weights by the
  reference's, applies a Gaussian length penalty (sigma = 6) and scales by 10. (As in that code, the length
  in the penalty counts bigrams, i.e. words - 1.) Values agree with ``pycocoevalcap`` to ~1e-9 (its BLEU
  adds 1e-15 / 1e-9 guards; this one returns exact zeros).
* VQA: accuracy ``min(#matching references / min(3, #references), 1)`` averaged over questions (Antol et al.
  2015's ``min(#humans / 3, 1)``; with one reference answer it is exact match), after the VQA answer
  normalization (lower case, punctuation and articles removed, number words to digits).

Tokenization for BLEU / CIDEr is lower-cased alphanumeric runs (``[a-z0-9]+``), standing in for the PTB
tokenizer of the COCO code (which needs Java); it differs only on contractions and hyphenation.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence

import numpy as np

_WORD = re.compile(r"[a-z0-9]+")
_NUMBERS = {w: str(i) for i, w in enumerate("zero one two three four five six seven eight nine ten".split())}
_ARTICLES = {"a", "an", "the"}


# ---- text ------------------------------------------------------------------------------------------------
def text_metrics(nll_nats, n_tokens, n_bytes) -> dict:
    """Perplexity per token and bits per UTF-8 byte from NLL sums (nats; scalars or per-document arrays)."""
    nll, tok, byt = (float(np.sum(np.asarray(x, np.float64))) for x in (nll_nats, n_tokens, n_bytes))
    if tok <= 0 or byt <= 0:
        raise ValueError(f"n_tokens ({tok}) and n_bytes ({byt}) must be positive")
    if nll < 0:
        raise ValueError(f"nll_nats must be a sum of non-negative NLLs, got {nll}")
    return {
        "nll_per_token": nll / tok,
        "perplexity": math.exp(nll / tok),
        "bits_per_byte": nll / math.log(2) / byt,
        "tokens": int(tok),
        "bytes": int(byt),
    }


# ---- tokenization and normalization ------------------------------------------------------------------------
def tokenize(text: str) -> list[str]:
    """Lower-cased alphanumeric words (punctuation dropped), the tokens BLEU / CIDEr compare."""
    return _WORD.findall(str(text).lower())


def normalize_caption(text: str) -> str:
    return " ".join(tokenize(text))


def normalize_answer(text: str) -> str:
    """VQA answer normalization: lower case, punctuation and articles dropped, number words -> digits."""
    return " ".join(_NUMBERS.get(w, w) for w in tokenize(text) if w not in _ARTICLES)


def _check(candidates: Sequence[str], references: Sequence[Sequence[str]]) -> None:
    if len(candidates) != len(references):
        raise ValueError(f"{len(candidates)} candidates for {len(references)} reference sets")
    if not candidates:
        raise ValueError("no candidates to score")
    for i, refs in enumerate(references):
        if isinstance(refs, str) or not len(refs):
            raise ValueError(f"references[{i}] must be a non-empty list of strings, got {refs!r}")


def _ngrams(words: list[str], n: int) -> Counter:
    return Counter(tuple(words[i : i + k]) for k in range(1, n + 1) for i in range(len(words) - k + 1))


# ---- captions ----------------------------------------------------------------------------------------------
def exact_match(candidates: Sequence[str], references: Sequence[Sequence[str]]) -> float:
    """Fraction of candidates equal (after :func:`normalize_caption`) to one of their references."""
    _check(candidates, references)
    hits = [normalize_caption(c) in {normalize_caption(r) for r in refs} for c, refs in zip(candidates, references)]
    return float(np.mean(hits))


def bleu(candidates: Sequence[str], references: Sequence[Sequence[str]], max_n: int = 4) -> dict:
    """Corpus BLEU-1..``max_n`` (module docstring): ``{"bleu1", ..., "brevity_penalty", "hyp_len", "ref_len",
    "precisions"}``."""
    _check(candidates, references)
    correct, guess = np.zeros(max_n), np.zeros(max_n)
    hyp_len = ref_len = 0
    for cand, refs in zip(candidates, references):
        words = tokenize(cand)
        ref_words = [tokenize(r) for r in refs]
        max_ref: Counter = Counter()
        for rw in ref_words:
            for g, c in _ngrams(rw, max_n).items():
                max_ref[g] = max(max_ref[g], c)
        for g, c in _ngrams(words, max_n).items():
            correct[len(g) - 1] += min(c, max_ref[g])
        for k in range(max_n):
            guess[k] += max(len(words) - k, 0)
        hyp_len += len(words)
        ref_len += min((abs(len(rw) - len(words)), len(rw)) for rw in ref_words)[1]
    prec = np.divide(correct, guess, out=np.zeros(max_n), where=guess > 0)
    bp = 1.0 if hyp_len > ref_len else (math.exp(1.0 - ref_len / hyp_len) if hyp_len else 0.0)
    out: dict = {"brevity_penalty": bp, "hyp_len": hyp_len, "ref_len": ref_len, "precisions": prec.tolist()}
    for k in range(1, max_n + 1):
        p = prec[:k]
        out[f"bleu{k}"] = 0.0 if np.any(p == 0) else bp * math.exp(float(np.mean(np.log(p))))
    return out


def cider_d(candidates: Sequence[str], references: Sequence[Sequence[str]], n: int = 4, sigma: float = 6.0):
    """CIDEr-D (module docstring): ``(corpus score, per-candidate scores)``. Document frequencies come from
    the references of the scored set, so score a whole evaluation split at once, not single captions."""
    _check(candidates, references)
    cand_counts = [_ngrams(tokenize(c), n) for c in candidates]
    ref_counts = [[_ngrams(tokenize(r), n) for r in refs] for refs in references]
    df: Counter = Counter()
    for refs in ref_counts:
        df.update({g for r in refs for g in r})
    log_n = math.log(float(len(references)))

    def vec(counts: Counter):
        v: list[dict] = [{} for _ in range(n)]
        norm = np.zeros(n)
        length = 0
        for g, tf in counts.items():
            k = len(g) - 1
            v[k][g] = w = float(tf) * (log_n - math.log(max(1.0, df[g])))
            norm[k] += w * w
            if k == 1:  # as the COCO code: the length penalty counts bigrams
                length += tf
        return v, np.sqrt(norm), length

    scores = np.zeros(len(candidates))
    for i, (cc, refs) in enumerate(zip(cand_counts, ref_counts)):
        vh, nh, lh = vec(cc)
        total = np.zeros(n)
        for r in refs:
            vr, nr, lr = vec(r)
            val = np.zeros(n)
            for k in range(n):
                val[k] = sum(min(w, vr[k].get(g, 0.0)) * vr[k].get(g, 0.0) for g, w in vh[k].items())
                if nh[k] != 0 and nr[k] != 0:
                    val[k] /= nh[k] * nr[k]
                val[k] *= math.exp(-((lh - lr) ** 2) / (2 * sigma**2))
            total += val
        scores[i] = float(np.mean(total)) / len(refs) * 10.0
    return float(scores.mean()), scores


def caption_metrics(candidates: Sequence[str], references: Sequence[Sequence[str]]) -> dict:
    """Exact match, BLEU-1..4 and CIDEr-D of a whole evaluation set."""
    b = bleu(candidates, references)
    return {
        "exact_match": exact_match(candidates, references),
        **{f"bleu{k}": b[f"bleu{k}"] for k in range(1, 5)},
        "cider_d": cider_d(candidates, references)[0],
        "n": len(candidates),
    }


# ---- VQA ---------------------------------------------------------------------------------------------------
def vqa_accuracy(predictions: Sequence[str], answers: Sequence[Sequence[str]]) -> float:
    """Mean VQA accuracy (module docstring) of predicted answers against reference answer lists."""
    _check(predictions, answers)
    acc = []
    for p, refs in zip(predictions, answers):
        hits = sum(normalize_answer(p) == normalize_answer(r) for r in refs)
        acc.append(min(hits / min(3, len(refs)), 1.0))
    return float(np.mean(acc))
