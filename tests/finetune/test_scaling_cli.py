"""``gato scaling``: equal tokens per preset, loss and normalized score vs tokens, figure 8 PNG."""

from __future__ import annotations

import json

import pytest

from gato.cli import main
from gato.finetune.scaling import ScalingConfig, plan
from gato.utils.precision import resolve_precision
from gato.utils.seeds import EVAL_SEED_BASE


def test_plan_matches_tokens_and_rejects_bad_requests():
    p = plan(ScalingConfig(presets=["tiny", "small"], tokens=10 * 8 * 1024, data=[], out=""))
    assert {k: (v["steps"], v["tokens_per_step"], v["save_every"]) for k, v in p.items()} == {
        "tiny": (10, 8192, 2),
        "small": (10, 8192, 2),
    }
    with pytest.raises(ValueError, match="different sequence lengths"):
        plan(ScalingConfig(presets=["debug", "tiny"], tokens=10**6, data=[], out=""))
    with pytest.raises(ValueError, match="less than one step"):
        plan(ScalingConfig(presets=["tiny"], tokens=100, data=[], out=""))
    with pytest.raises(ValueError, match="distinct"):
        plan(ScalingConfig(presets=["tiny", "tiny"], tokens=10**6, data=[], out=""))
    with pytest.raises(ValueError, match="unknown preset"):
        plan(ScalingConfig(presets=["huge"], tokens=10**6, data=[], out=""))
    with pytest.raises(ValueError, match="--precision 'fp16': must be 'auto', 'bf16' or 'fp32'"):
        plan(ScalingConfig(presets=["tiny"], tokens=10**6, data=[], out="", precision="fp16"))


def test_scaling_end_to_end(toy_provider, toy_data, tmp_path):
    out = tmp_path / "scaling"
    args = [
        "scaling",
        "--presets",
        "debug",
        "tiny",
        "--tokens",
        "512",
        "--batch-size",
        "2",
        "--seq-len",
        "64",
        "--data",
        str(toy_data),
        "--out",
        str(out),
        "--eval-points",
        "2",
        "--eval-episodes",
        "2",
        "--eval-tasks",
        "ftoy/Pick-v0",
        "--no-progress",
    ]
    assert main(args) == 0
    s = json.loads((out / "scaling.json").read_text())
    assert s["eval_tasks"] == ["ftoy/Pick-v0"]
    assert s["eval_seed"] == EVAL_SEED_BASE  # + --seed 0: apart from the collection seeds
    assert s["config"]["precision"] == resolve_precision("auto", "auto")[0]  # resolved, never "auto"
    state = json.loads(next((out / "debug").glob("checkpoint-*/trainer_state.json")).read_text())
    assert state["train_config"]["precision"] == s["config"]["precision"]
    for p, params in (("debug", 1_139_456), ("tiny", 6_651_168)):
        v = s["presets"][p]
        assert v["steps"] == 4 and v["params"] == params
        assert [x["tokens"] for x in v["loss"]] == [128, 256, 384, 512]
        assert [(e["step"], e["tokens"]) for e in v["evals"]] == [(2, 256), (4, 512)]
        for e in v["evals"]:
            t = e["tasks"]["ftoy/Pick-v0"]
            assert e["score"] == pytest.approx(t["normalized_score"]) == pytest.approx(e["domains"]["ftoy"])
    assert (out / "scaling.png").stat().st_size > 10_000
