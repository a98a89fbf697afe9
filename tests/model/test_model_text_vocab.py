"""``config.text_vocab_size``: the output leaves out the text ids no tokenizer piece has, and nothing else moves."""

import json

import pytest
import torch
import torch.nn.functional as F
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset
from gato.tokenizers.constants import CONTINUOUS_OFFSET, DISCRETE_VOCAB, TEXT_VOCAB, VOCAB_SIZE

N = 1500  # text ids kept: the synthetic batches' text ids are < 300, discrete values < 1024


def _pair(**kw):
    """The literal model and the same weights with the output narrowed to ``N`` text ids."""
    torch.manual_seed(0)
    full = GatoModel(get_preset("debug", stochastic_depth=0.0, **kw)).eval()
    live = GatoModel(full.config.replace(text_vocab_size=N)).eval()
    live.load_state_dict(full.state_dict())
    return full, live


def _batch(seed=0, t=64, train=True):
    return SyntheticSampler(seq_len=t, batch_size=3, seed=seed, train=train).batch_at(0)


@pytest.mark.parametrize("kw", [{}, dict(value_embedding=True, continuous_output_sigma=0.1)])
def test_left_out_ids_are_minus_inf_and_every_other_logit_is_unchanged(kw):
    full, live = _pair(**kw)
    batch = _batch(train=False)
    with torch.no_grad():
        a, b = full(batch, logits="all").logits, live(batch, logits="all").logits
    assert b.shape == a.shape and b.shape[-1] == VOCAB_SIZE  # column i is still id i
    assert torch.isneginf(b[..., N:TEXT_VOCAB]).all()
    torch.testing.assert_close(b[..., :N], a[..., :N].to(b.dtype))
    torch.testing.assert_close(b[..., TEXT_VOCAB:], a[..., TEXT_VOCAB:].to(b.dtype))
    with torch.no_grad():  # a vocab_range straddling the left-out ids, and one inside the continuous bins
        r = live(batch, logits="last", vocab_range=(N - 10, CONTINUOUS_OFFSET + 20)).logits
        torch.testing.assert_close(r, b[:, -1, N - 10 : CONTINUOUS_OFFSET + 20])
        r = live(batch, logits="last", vocab_range=(CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + 7)).logits
        torch.testing.assert_close(r, b[:, -1, CONTINUOUS_OFFSET : CONTINUOUS_OFFSET + 7])


@pytest.mark.parametrize("kw", [{}, dict(continuous_label_sigma=8.0), dict(continuous_output_sigma=0.1)])
def test_loss_is_the_cross_entropy_with_the_left_out_ids_masked(kw):
    full, live = _pair(**kw)
    batch = _batch(1)
    out = live(batch)
    with torch.no_grad():
        ref = full(batch, logits="all")  # the literal logits, then the left-out ids masked by hand
    logits = ref.logits[:, :-1][batch["loss_mask"][:, 1:]].float()
    logits[:, N:TEXT_VOCAB] = -torch.inf
    targets = batch["tokens"][:, 1:][batch["loss_mask"][:, 1:]]
    if not kw:
        torch.testing.assert_close(out.token_loss, F.cross_entropy(logits, targets, reduction="none"))
    assert out.token_loss.shape == targets.shape and torch.isfinite(out.loss)
    assert out.loss < ref.loss  # the softmax lost ~24,000 terms, so the same weights score a lower loss
    # the left-out rows get no gradient (the literal softmax pushes every one of them down)
    out.loss.backward()
    full(batch).loss.backward()
    assert live.embed.wte.weight.grad[N:TEXT_VOCAB].abs().sum() == 0
    assert full.embed.wte.weight.grad[N:TEXT_VOCAB].abs().amin(-1).gt(0).all()
    # out.logits reads as id columns, -inf where left out
    assert out.logits.shape == (targets.numel(), VOCAB_SIZE) and torch.isneginf(out.logits[:, N:TEXT_VOCAB]).all()
    torch.testing.assert_close(out.logits[:, :N].float(), logits[:, :N], atol=1e-5, rtol=1e-5)


def test_a_target_the_output_leaves_out_is_refused_by_name():
    _, live = _pair()
    batch = _batch(2)
    sel = batch["loss_mask"][:, 1:].nonzero()[0]
    batch["tokens"][sel[0], sel[1] + 1] = N + 3
    with pytest.raises(ValueError, match=r"target id 1503 .*text_vocab_size=1500"):
        live(batch)


def test_bad_sizes_are_refused_and_old_configs_load_with_all_ids(tmp_path):
    for bad in (-1, 5, DISCRETE_VOCAB - 1, TEXT_VOCAB + 1, 2.5):
        with pytest.raises(ValueError, match="text_vocab_size"):
            get_preset("debug", text_vocab_size=bad)
    get_preset("debug", text_vocab_size=DISCRETE_VOCAB)
    full, _ = _pair()
    full.save_pretrained(tmp_path)
    cfg = json.loads((tmp_path / "config.json").read_text())
    cfg.pop("text_vocab_size")
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    loaded = GatoModel.from_pretrained(tmp_path)
    assert loaded.config.text_vocab_size == 0
    batch = _batch(3)
    with torch.no_grad():
        torch.testing.assert_close(loaded(batch).loss, full(batch).loss)
