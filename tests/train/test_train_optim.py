import math

import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset
from gato.train.config import PRESET_DEFAULTS, TrainConfig
from gato.train.distributed import DistInfo
from gato.train.metrics import LossStats
from gato.train.optim import WARMUP_START_LR, build_optimizer, lr_at, param_groups


def test_warmup_then_cosine_to_a_tenth():
    kw = dict(max_lr=1e-4, warmup_steps=100, decay_steps=1100, min_lr_ratio=0.1, constant=False)
    assert lr_at(0, **kw) == pytest.approx(WARMUP_START_LR)
    assert lr_at(50, **kw) == pytest.approx(WARMUP_START_LR + (1e-4 - WARMUP_START_LR) / 2)
    assert lr_at(100, **kw) == pytest.approx(1e-4)
    assert lr_at(600, **kw) == pytest.approx(1e-5 + 0.5 * 9e-5)  # half-way down the cosine
    assert lr_at(1100, **kw) == pytest.approx(1e-5) and lr_at(5000, **kw) == pytest.approx(1e-5)
    lrs = [lr_at(s, **kw) for s in range(100, 1101)]
    assert all(a >= b for a, b in zip(lrs, lrs[1:]))
    assert lr_at(7, **{**kw, "constant": True}) == 1e-4


def test_table_d1_learning_rates():
    assert PRESET_DEFAULTS["gato-79m"]["lr"] == 1e-4
    assert PRESET_DEFAULTS["gato-364m"]["lr"] == 2e-4
    assert PRESET_DEFAULTS["gato-1.18b"]["lr"] == 1e-4
    cfg = TrainConfig(out="x", preset="gato-364m").resolved()
    assert (cfg.lr, cfg.warmup_steps, cfg.decay_steps, cfg.batch_size, cfg.seq_len) == (
        2e-4,
        15000,
        1_000_000,
        512,
        1024,
    )
    ft = TrainConfig(out="x", preset="tiny", finetune=True, init_from="ckpt").resolved()
    assert ft.lr == 1e-5 and ft.dropout == 0.1
    with pytest.raises(ValueError, match="valid presets: debug, tiny"):
        TrainConfig(out="x", preset="huge").resolved()


def test_no_weight_decay_on_norms_biases_and_position_tables():
    model = GatoModel(get_preset("debug"))
    decay, no_decay = param_groups(model, 0.1)
    names = {id(p): n for n, p in model.named_parameters()}
    no_decay_names = {names[id(p)] for p in no_decay["params"]}
    decay_names = {names[id(p)] for p in decay["params"]}
    assert {"embed.obs_pos.weight", "embed.patch_row.weight", "embed.patch_col.weight"} <= no_decay_names
    assert all(
        n.endswith("bias") or "ln" in n or "norm" in n or "embed.obs_pos" in n or "patch_" in n for n in no_decay_names
    )
    assert {"embed.wte.weight", "blocks.0.attn.qkv.weight", "embed.patch.stem.weight"} <= decay_names
    assert len(decay_names) + len(no_decay_names) == len(list(model.parameters()))
    opt = build_optimizer(model, finetune=False, lr=1e-3, weight_decay=0.1)
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["betas"] == (0.9, 0.95) and opt.defaults["eps"] == 1e-8
    assert type(build_optimizer(model, finetune=True, lr=1e-5, weight_decay=0.1)) is torch.optim.Adam


def test_loss_stats_per_kind_and_domain_match_brute_force():
    torch.manual_seed(0)
    model = GatoModel(get_preset("debug", stochastic_depth=0.0)).eval()
    sampler = SyntheticSampler(seq_len=64, batch_size=6, seed=3)
    batch = sampler.batch_at(0)
    with torch.no_grad():
        out = model(batch)
    stats = LossStats(sampler.domains)
    stats.update(out, batch)
    got = stats.reduce(DistInfo())
    b, t = out.target_index.unbind(1)
    act = batch["is_action"][b, t]
    assert got["loss"] == pytest.approx(out.loss.item(), rel=1e-6)
    assert got["loss/action"] == pytest.approx(out.token_loss[act].mean().item(), rel=1e-6)
    assert got["loss/text"] == pytest.approx(out.token_loss[~act].mean().item(), rel=1e-6)
    for i, name in enumerate(sampler.domains):
        sel = batch["domain"][b] == i
        assert got[f"loss/domain/{name}"] == pytest.approx(out.token_loss[sel].mean().item(), rel=1e-6)
    assert stats.reduce(DistInfo()) == {}  # reset after reduce
    assert math.isfinite(got["loss"])


def test_plain_cpu_parameters_get_the_fused_kernel_for_both_optimizers():
    model = GatoModel(get_preset("debug"))
    for finetune in (False, True):
        opt = build_optimizer(model, finetune=finetune, lr=1e-3, weight_decay=0.1)
        assert all(g["fused"] for g in opt.param_groups)
