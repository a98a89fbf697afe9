import math

import numpy as np
import pytest

from gato.vl.metrics import (
    bleu,
    caption_metrics,
    cider_d,
    exact_match,
    normalize_answer,
    text_metrics,
    vqa_accuracy,
)

CANDS = ["a small red circle above a blue square", "a green circle"]
REFS = [
    ["a small red circle above a large blue square", "a large blue square below a small red circle"],
    ["a green triangle"],
]


def test_text_metrics_hand_values():
    # 3 documents: 10 tokens, 40 bytes in all; total NLL = 10 * ln 4 nats -> perplexity 4, 20 bits / 40 bytes
    m = text_metrics([3 * math.log(4), 5 * math.log(4), 2 * math.log(4)], [3, 5, 2], [12, 20, 8])
    assert m["perplexity"] == pytest.approx(4.0) and m["bits_per_byte"] == pytest.approx(0.5)
    assert m["tokens"] == 10 and m["bytes"] == 40
    with pytest.raises(ValueError, match="positive"):
        text_metrics(1.0, 0, 10)


def test_bleu_hand_computed_single_sentence():
    # p1 = 8/8, p2 = 6/7, p3 = 4/6, p4 = 3/5; c = 8, closest r = 9 -> BP = exp(1 - 9/8)
    b = bleu(CANDS[:1], REFS[:1])
    assert b["precisions"] == pytest.approx([1, 6 / 7, 4 / 6, 3 / 5])
    assert b["brevity_penalty"] == pytest.approx(math.exp(-1 / 8))
    assert b["bleu4"] == pytest.approx(math.exp(-1 / 8) * (6 / 7 * 4 / 6 * 3 / 5) ** 0.25)  # 0.67529...


def test_bleu_and_cider_match_reference_implementations():
    # pycocoevalcap 1.2: Bleu(4).compute_score / Cider().compute_score on these tokenized strings
    b = bleu(CANDS, REFS)
    coco_bleu = [0.8300915601056766, 0.7678035328646269, 0.6750360223278976, 0.6407117596786377]
    assert [b[f"bleu{k}"] for k in range(1, 5)] == pytest.approx(coco_bleu, rel=1e-8)
    # sacrebleu 2.6.0 corpus_bleu(tokenize="none", smooth_method="none", lowercase=True): 64.07117598241614
    assert b["bleu4"] * 100 == pytest.approx(64.07117598241614, rel=1e-12)
    score, per = cider_d(CANDS, REFS)
    assert score == pytest.approx(4.140671619641875, rel=1e-12)
    assert per == pytest.approx([5.78134324, 2.5], rel=1e-8)


def test_bleu_edge_cases():
    assert bleu(["a b c"], [["x y z"]])["bleu4"] == 0.0
    assert bleu(["red"], [["red"]])["bleu4"] == 0.0  # no 4-grams: BLEU-4 is 0, BLEU-1 is 1
    assert bleu(["red"], [["red"]])["bleu1"] == 1.0
    same = bleu(["the cat sat on the mat"], [["The cat sat on the mat."]])
    assert same["bleu4"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="candidates"):
        bleu(["a"], [])
    with pytest.raises(ValueError, match="non-empty list"):
        bleu(["a"], ["a"])


def test_cider_rewards_exact_and_orders_quality():
    refs = [["a small red circle"], ["a large blue square"], ["a green triangle left of a white diamond"]]
    perfect, _ = cider_d([r[0] for r in refs], refs)
    worse, per = cider_d(["a small red circle", "a large blue circle", "a green diamond"], refs)
    assert perfect > worse and per[0] > per[1] > 0


def test_exact_match_and_vqa_accuracy():
    assert exact_match(["A small red circle.", "a red square"], [["a small red circle"], ["a blue square"]]) == 0.5
    assert normalize_answer("Two!") == "2" and normalize_answer("the Red") == "red"
    assert vqa_accuracy(["2", "yes"], [["two"], ["no"]]) == 0.5  # one reference: exact match
    ten = ["red"] * 2 + ["orange"] * 8
    assert vqa_accuracy(["red"], [ten]) == pytest.approx(2 / 3)  # min(#humans / 3, 1)
    assert vqa_accuracy(["orange"], [ten]) == 1.0


def test_caption_metrics_keys():
    m = caption_metrics(CANDS, REFS)
    assert set(m) == {"exact_match", "bleu1", "bleu2", "bleu3", "bleu4", "cider_d", "n"} and m["n"] == 2
    assert m["exact_match"] == 0.0 and 0 < m["bleu4"] < 1 and np.isfinite(m["cider_d"])
