import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset
from gato.train import TrainConfig, train
from gato.train.compiling import compile_blocks
from gato.train.config import PRESET_DEFAULTS


def _cfg(out, **kw):
    base = dict(preset="debug", steps=3, seq_len=48, batch_size=2, save_every=3, log_every=1, progress=False)
    return TrainConfig(out=str(out), precision="fp32", **{**base, **kw})


def _sampler():
    return SyntheticSampler(seq_len=48, batch_size=2, seed=0)


def test_compile_is_on_for_the_cpu_presets_only_and_can_be_turned_off():
    assert TrainConfig(out="r", preset="tiny").resolved().compile is True
    assert TrainConfig(out="r", preset="small").resolved().compile is True
    for preset in ("debug", "gato-79m", "gato-364m", "gato-1.18b"):
        assert TrainConfig(out="r", preset=preset).resolved().compile is False
    assert TrainConfig(out="r", preset="tiny", compile=False).resolved().compile is False
    assert {d["compile"] for d in PRESET_DEFAULTS.values()} == {True, False}


def _failing_compile(self, *args, **kwargs):
    def boom(*a, **k):
        raise RuntimeError("no C++ compiler found\nmore detail")

    self._compiled_call_impl = boom


def test_a_failed_compilation_warns_and_trains_eager_exactly(tmp_path, monkeypatch):
    eager = train(_cfg(tmp_path / "e", compile=False), _sampler())
    monkeypatch.setattr(torch.nn.Module, "compile", _failing_compile)
    with pytest.warns(UserWarning, match=r"--compile: compilation failed \(RuntimeError: no C\+\+ compiler found\)"):
        fallback = train(_cfg(tmp_path / "f", compile=True), _sampler())
    assert [h["loss"] for h in fallback] == [h["loss"] for h in eager]


def test_compile_blocks_leaves_no_gradients_and_no_rng_draws():
    model = GatoModel(get_preset("debug", stochastic_depth=0.5))
    torch.manual_seed(0)
    expected = torch.rand(3)
    torch.manual_seed(0)
    took = compile_blocks(model, 2, 16, torch.autocast("cpu", enabled=False))
    assert took is not None and took > 0
    assert torch.equal(torch.rand(3), expected)  # the dummy pass drew under fork_rng
    assert all(p.grad is None for p in model.parameters())
    assert all(b._compiled_call_impl is not None for b in model.blocks)


def test_compiled_training_follows_the_eager_run(tmp_path):
    """Stochastic depth on: a warm-up that drew random numbers would change which blocks are skipped."""
    eager = train(_cfg(tmp_path / "e", compile=False, stochastic_depth=0.3), _sampler())
    compiled = train(_cfg(tmp_path / "c", compile=True, stochastic_depth=0.3), _sampler())
    for a, b in zip(eager, compiled, strict=True):
        assert a["loss"] == pytest.approx(b["loss"], abs=2e-4)


def test_fine_tuning_does_not_compile_unless_asked():
    ft = dict(out="r", preset="tiny", finetune=True, init_from="ckpt")
    assert TrainConfig(**ft).resolved().compile is False
    assert TrainConfig(**ft, compile=True).resolved().compile is True


def test_blocks_compiled_for_masked_batches_do_not_compile_again_on_a_real_mask():
    from gato.model.masks import history_mask

    model = GatoModel(get_preset("debug", stochastic_depth=0.0))
    assert compile_blocks(model, 2, 16, torch.autocast("cpu", enabled=False), masked=True) is not None
    act = torch.zeros(2, 16, dtype=torch.bool)
    act[:, 3::4] = True  # timesteps of 4 tokens, the last one an action
    mask = history_mask(act, torch.tensor([0, 16]))
    x = torch.randn(2, 16, model.config.d_model, requires_grad=True)
    with torch._dynamo.config.patch(error_on_recompile=True):
        for i, block in enumerate(model.blocks):
            x = block(x, None, i, mask, None if not model.config.rope else _rot(model, 2, 16))
    x.sum().backward()


def _rot(model, b, t):
    from gato.model.modeling_gato import rotary_tables

    return rotary_tables(torch.arange(t).expand(b, t), model.config.head_dim, model.config.rope_base)
