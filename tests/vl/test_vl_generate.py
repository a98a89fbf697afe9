"""Text generation (KV cache vs full recompute, text range, EOS), dialogue context, and held-out evaluation."""

import math

import numpy as np
import pytest
import torch

from gato.model import GatoModel, get_preset
from gato.tokenizers.sequence import TokenSequence, collate
from gato.vl.evaluate import evaluate_vl, text_windows
from gato.vl.generate import Dialogue, Generator, generate, generate_text, row_generators, text_sequence
from gato.vl.scenes import build_synthetic_vl, make_caption_examples
from gato.vl.sequences import caption_prompt
from gato.vl.store import Document, write_documents

torch.set_num_threads(1)

DOCS = {
    "train": [Document("t0", "t0", "a small red circle in the top left\nand a square")],
    "heldout": [
        Document("h0", "h0", "\n".join(f"line {i}: a large blue square below a small green circle" for i in range(6))),
        Document("h1", "h1", "the white diamond is at the bottom right\nof the picture"),
    ],
}


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    return GatoModel(get_preset("debug")).eval()


@pytest.fixture(scope="module")
def vl_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("vl")
    build_synthetic_vl(root, n_train=4, n_heldout=6, seed=0)
    write_documents(root, "text/toy", DOCS)
    return root


def _prompts(tok):
    img = make_caption_examples(2, "heldout")
    return [
        text_sequence(np.r_[tok.eos_id, tok.encode("a small red circle")]),
        caption_prompt(tok, img[0].image),
        caption_prompt(tok, img[1].image, "what colour is the triangle?"),
        text_sequence(tok.encode("from left to right: a large green square, a")),
    ]


@pytest.fixture(scope="module")
def sharp_model():
    """Large random weights: outputs depend on the context, so cache errors would change the tokens."""
    torch.manual_seed(0)
    return GatoModel(get_preset("debug", init_std=0.3)).eval()


def test_cached_generation_equals_full_recompute_and_batching_is_invisible(sharp_model, vl_tok):
    prompts = _prompts(vl_tok)
    kw = dict(eos_id=vl_tok.eos_id, text_vocab=vl_tok.vocab_size, max_new_tokens=12)
    cached = generate(sharp_model, prompts, **kw)
    assert cached == generate(sharp_model, prompts, use_cache=False, **kw)
    assert all(len(set(g)) > 1 for g in cached) and len({tuple(g) for g in cached}) == len(prompts)
    singles = [generate(sharp_model, [p], **kw)[0] for p in prompts]  # left padding in a batch changes nothing
    assert singles == cached
    sampled = generate(sharp_model, prompts, temperature=1.0, generators=row_generators(0, 4), **kw)
    assert sampled == generate(
        sharp_model, prompts, temperature=1.0, generators=row_generators(0, 4), use_cache=False, **kw
    )
    assert sampled != cached


def test_sampling_is_restricted_to_the_text_range(model, vl_tok):
    m = GatoModel(model.config).eval()
    m.load_state_dict(model.state_dict())
    with torch.no_grad():  # make ids 1000..1999 (text ids outside this tokenizer) and continuous ids dominate
        m.ln_f.bias.normal_(0, 1)
        m.embed.wte.weight[1000:2000] = 5 * m.ln_f.bias
        m.embed.wte.weight[32000:] = 5 * m.ln_f.bias
    prompts = _prompts(vl_tok)
    logits = m(collate(prompts[:1], len(prompts[0]), train=False), logits="last").logits
    assert int(logits.argmax()) >= 1000  # unrestricted, the model would leave the tokenizer's range
    for temperature in (0.0, 1.0, 5.0):
        out = generate(
            m,
            prompts,
            eos_id=vl_tok.eos_id,
            text_vocab=vl_tok.vocab_size,
            max_new_tokens=10,
            temperature=temperature,
            generators=row_generators(0, len(prompts)),
        )
        ids = np.concatenate([np.asarray(g, np.int64) for g in out])
        assert len(ids) and ids.min() >= 0 and ids.max() < vl_tok.vocab_size


def test_generation_stops_at_eos_and_sampling_is_seeded(model, vl_tok):
    prompts = _prompts(vl_tok)[:1]
    kw = dict(text_vocab=vl_tok.vocab_size, max_new_tokens=12, temperature=1.0)
    ref = generate(model, prompts, eos_id=vl_tok.eos_id, generators=row_generators(1, 1), **kw)[0]
    k = next(i for i in range(1, len(ref)) if ref[i] not in ref[:i])
    # declare the k-th sampled token to be EOS: the same draws must stop right before it and not return it
    cut = generate(model, prompts, eos_id=ref[k], generators=row_generators(1, 1), **kw)[0]
    assert len(ref) == 12 and cut == ref[:k]
    gen = Generator(model, vl_tok)
    a = generate_text(gen, _prompts(vl_tok), temperature=1.0, seed=3, max_new_tokens=8)
    b = generate_text(gen, _prompts(vl_tok), temperature=1.0, seed=3, max_new_tokens=8, batch_size=1)
    assert a == b  # per-prompt generators: same samples whatever the batching
    with pytest.raises(ValueError, match="outside the text range"):
        generate(model, prompts, eos_id=vl_tok.vocab_size, text_vocab=vl_tok.vocab_size)


def test_dialogue_keeps_turns_and_truncates_oldest(model, vl_tok):
    gen = Generator(model, vl_tok, max_context=96)
    d = Dialogue(gen, "a chat between a user and gato", max_tokens=8, temperature=0.0)
    first = d.reply("where is the red circle")
    ctx = vl_tok.decode(d.context_ids("and the square"))
    assert "where is the red circle" in ctx and ctx.endswith("User: and the square Gato:")
    assert first == d.turns[0][1] and "User:" not in first
    for i in range(12):
        d.reply(f"question number {i} about a large white diamond")
    ids = d.context_ids("last one")
    assert len(ids) <= 96 - 8 and vl_tok.decode(ids).endswith("User: last one Gato:")
    assert "where is the red circle" not in vl_tok.decode(ids)  # the oldest turns were dropped


def test_evaluate_vl_keys_and_finite_values(model, vl_tok, vl_root):
    res = evaluate_vl(model, [vl_root], tokenizer=vl_tok, max_examples=4, seq_len=32, seed=0)
    assert set(res) == {"text/toy", "vision/captions-synthetic", "vision/vqa-synthetic"}
    text = res["text/toy"]
    assert text["kind"] == "text" and text["n"] <= 4
    for key in ("perplexity", "bits_per_byte", "nll_per_token"):
        assert math.isfinite(text[key]) and text[key] > 0
    cap = res["vision/captions-synthetic"]
    assert cap["kind"] == "captions" and cap["n"] == 4 and len(cap["samples"]) == 3
    for key in ("exact_match", "bleu1", "bleu4", "cider_d"):
        assert math.isfinite(cap[key]) and cap[key] >= 0
    vqa = res["vision/vqa-synthetic"]
    assert vqa["kind"] == "vqa" and vqa["n"] == 4 and 0 <= vqa["vqa_accuracy"] <= 1
    again = evaluate_vl(model, [vl_root / "vision__captions-synthetic"], tokenizer=vl_tok, max_examples=4, seed=0)
    assert again["vision/captions-synthetic"]["samples"] == cap["samples"]  # same seed, same examples


def test_text_bits_per_byte_equal_nats_over_ln2_over_bytes(model, vl_tok, vl_root):
    nll, n_tok, n_bytes, longest = 0.0, 0, 0, 0  # independent: one forward per whole document
    for d in DOCS["heldout"]:
        ids = np.r_[vl_tok.eos_id, vl_tok.encode(d.text), vl_tok.eos_id]
        batch = collate([text_sequence(ids)], len(ids), train=False)
        with torch.no_grad():
            logp = torch.log_softmax(model(batch, logits="all").logits[0].double(), -1)
        nll -= float(logp[torch.arange(len(ids) - 1), torch.as_tensor(ids[1:])].sum())
        n_tok += len(ids) - 1
        n_bytes += len(d.text.encode("utf-8"))
        longest = max(longest, len(ids))
    task = [vl_root / "text__toy"]
    whole = evaluate_vl(model, task, tokenizer=vl_tok, max_examples=100, seq_len=longest)["text/toy"]
    assert whole["n"] == 2 and whole["tokens"] == n_tok and whole["bytes"] == n_bytes
    assert whole["bits_per_byte"] == pytest.approx(nll / math.log(2) / n_bytes, rel=1e-5)
    assert whole["nll_per_token"] == pytest.approx(nll / n_tok, rel=1e-5)
    assert math.log(whole["perplexity"]) == pytest.approx(nll / n_tok, rel=1e-5)
    short = evaluate_vl(model, task, tokenizer=vl_tok, max_examples=100, seq_len=16)["text/toy"]
    assert not short["truncated"] and short["documents"] == 2 and short["n"] > 2
    assert short["tokens"] == n_tok and short["bytes"] == n_bytes  # overlapping windows score each token once
    assert short["bits_per_byte"] == pytest.approx(short["nll_per_token"] * n_tok / math.log(2) / n_bytes)


def test_text_windows_budget_cuts_a_document_at_a_line_break(vl_tok):
    docs = DOCS["heldout"][:1]
    full, full_bytes, info = text_windows(vl_tok, docs, 16, 1000)
    assert not info["truncated"] and len(full) > 3
    ws, n_bytes, info = text_windows(vl_tok, docs, 16, 3)
    assert info["truncated"] and 1 <= len(ws) <= 3 and 0 < n_bytes < full_bytes
    prefix = docs[0].text.encode("utf-8")[:n_bytes].decode("utf-8")
    assert docs[0].text[len(prefix)] == "\n"  # cut right before a line break
    scored = sum(int(w.loss_mask.sum()) for w in ws)
    assert scored == len(vl_tok.encode(prefix))  # the prefix's ids, not the EOS after the cut
    assert isinstance(ws[0], TokenSequence)


def test_unk_and_bos_are_never_generated(model, vl_tok):
    """<unk> decodes as '⁇': even a model that prefers it, sampled hot, never emits it through generate_text."""
    m = GatoModel(model.config).eval()
    m.load_state_dict(model.state_dict())
    with torch.no_grad():
        m.ln_f.bias.normal_(0, 1)
        m.embed.wte.weight[vl_tok.unk_id] = 5 * m.ln_f.bias
        m.embed.wte.weight[vl_tok.bos_id] = 5 * m.ln_f.bias
    prompts = _prompts(vl_tok)
    kw = dict(eos_id=vl_tok.eos_id, text_vocab=vl_tok.vocab_size, max_new_tokens=10)
    assert vl_tok.unk_id in generate(m, prompts, **kw)[0]  # unbanned, the model emits it
    out = generate(
        m,
        prompts,
        banned_ids=[vl_tok.unk_id, vl_tok.bos_id],
        temperature=2.0,
        generators=row_generators(0, len(prompts)),
        **kw,
    )
    assert not {vl_tok.unk_id, vl_tok.bos_id} & set(np.concatenate([np.asarray(g) for g in out]).tolist())
    assert all("⁇" not in t for t in generate_text(Generator(m, vl_tok), prompts, temperature=2.0, seed=0))
    with pytest.raises(ValueError, match="exclude eos_id"):
        generate(m, prompts, banned_ids=[vl_tok.eos_id], **kw)
