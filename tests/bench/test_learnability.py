"""bench/learnability.py's pieces: arm names map to the right training flags, and the 1-nearest-neighbour floor
replays the expert on the states it stored (so a failing floor is the task's, not the lookup's)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import learnability as lb  # noqa: E402


def test_arms_map_to_training_flags():
    assert lb.arm_overrides("preset") == {}
    base = lb.arm_overrides("base")
    assert not any(v for k, v in base.items() if k not in ("label_sigma", "observation_lookup"))
    assert base["label_sigma"] == 0.0 and base["observation_lookup"] is True  # the paper's embedding
    assert base["output_sigma"] == 0.0  # and the paper's tied output
    assert lb.arm_overrides("ve+nl+pk") | {} == {
        **base,
        "value_embedding": True,
        "observation_lookup": False,
        "pack": True,
    }
    ve_za = lb.arm_overrides("ve+za")
    assert ve_za["value_embedding"] and ve_za["zero_action_inputs"] and not ve_za["obs_text_targets"]
    assert lb.arm_overrides("ls")["label_sigma"] == lb.LABEL_SIGMA
    assert lb.arm_overrides("ve+go")["output_sigma"] == lb.OUTPUT_SIGMA > 0
    assert lb.arm_overrides("ew")["early_windows"] == lb.EARLY_WINDOWS > 0
    assert base["early_windows"] == 0.0
    # on the preset: only what the parts turn on, every other field left to the preset
    assert lb.arm_overrides("preset+ew") == {"early_windows": lb.EARLY_WINDOWS}
    assert lb.arm_overrides("preset+za+nl") == {"zero_action_inputs": True, "observation_lookup": False}
    with pytest.raises(ValueError, match="unknown part"):
        lb.arm_overrides("ve+bogus")
    with pytest.raises(ValueError, match="unknown part"):
        lb.arm_overrides("preset+bogus")


def test_nearest_neighbour_returns_the_stored_expert_action(tmp_path):
    from gato.data.collect import collect_task
    from gato.data.store import load_episodes

    collect_task("control/CartPole-v1", tmp_path, episodes=2, seed=0, workers=1, progress=False)
    task_dir = tmp_path / "control__CartPole-v1"
    nn = lb.NearestNeighbour(task_dir)
    ep = load_episodes(task_dir).episodes[0]
    for t in (0, 5, 17):
        assert nn.act(ep.observations[""][t]) == int(np.asarray(ep.actions[""][t]))
    assert nn.states == sum(e.length for e in load_episodes(task_dir).episodes)


def test_markdown_table_has_one_row_per_run():
    row = dict(
        task="control/CartPole-v1",
        arm="ve",
        steps=3,
        tokens=6144,
        normalized=99.5,
        success_rate=None,
        mean_return=498.0,
        nn_normalized=95.6,
    )
    table = lb.markdown([row, {**row, "arm": "base", "normalized": None}])
    lines = table.splitlines()
    assert len(lines) == 4 and "| ve | 3 | 6,144 | 99.5 | – | 498.00 | 95.6 |" in lines[2] and "| – |" in lines[3]


def test_continuous_actions_tells_box_from_discrete_tasks():
    assert lb.continuous_actions("control/Pendulum-v1") and not lb.continuous_actions("control/CartPole-v1")


def test_preset_runs_are_cached_per_preset_config(monkeypatch):
    from gato.model import configuration_gato

    digest = lb.preset_digest()
    assert len(digest) == 8 and digest == lb.preset_digest()
    tiny = configuration_gato.PRESETS["tiny"]
    monkeypatch.setitem(configuration_gato.PRESETS, "tiny", tiny.replace(continuous_output_sigma=0.0))
    assert lb.preset_digest() != digest  # a run under an earlier preset is not reused as 'preset'
    monkeypatch.setitem(configuration_gato.PRESETS, "tiny", tiny)
    from gato.train import config as train_config

    assert lb.preset_digest() == digest
    monkeypatch.setitem(train_config.PRESET_DEFAULTS, "tiny", {**train_config.PRESET_DEFAULTS["tiny"], "lr": 3e-3})
    assert lb.preset_digest() != digest  # and so is a change of the preset's training defaults


def test_a_finished_run_is_reused_only_under_the_config_it_trained(tmp_path):
    import json

    from gato.model import GatoConfig

    run = tmp_path / "run"
    ckpt = run / "checkpoint-7"
    ckpt.mkdir(parents=True)
    (ckpt / "trainer_state.json").write_text("{}")
    assert not lb.cached_run_matches(tmp_path / "nothing", "ve+za")  # no checkpoint: nothing to reuse
    now = lb.arm_model_config("ve+za")
    assert now["zero_action_inputs"] and now["value_embedding"] and now["name"] == "tiny"
    (ckpt / "config.json").write_text(json.dumps(now))
    assert lb.cached_run_matches(run, "ve+za")
    assert not lb.cached_run_matches(run, "ve")  # another arm's config
    assert not lb.cached_run_matches(run, "ve+za", preset="small")
    # a config saved before a field existed reads as the field's class default: stale where the arm sets it
    old = {k: v for k, v in now.items() if k not in ("continuous_output_sigma",)}
    (ckpt / "config.json").write_text(json.dumps(old))
    assert lb.cached_run_matches(run, "ve+za")  # the arm's value is the class default (0.0)
    (ckpt / "config.json").write_text(json.dumps({**now, "continuous_output_sigma": 0.1}))
    assert not lb.cached_run_matches(run, "ve+za")
    # the output's text ids follow the task's tokenizer: any narrowed size matches, all 32,000 (a run from before
    # --live-vocab) does not
    assert now["text_vocab_size"] > 0
    (ckpt / "config.json").write_text(json.dumps({**now, "text_vocab_size": 4000}))
    assert lb.cached_run_matches(run, "ve+za")
    (ckpt / "config.json").write_text(json.dumps({**now, "text_vocab_size": 0}))
    assert not lb.cached_run_matches(run, "ve+za")
    assert GatoConfig.from_dict(now).continuous_output_sigma == 0.0
