"""bench/trace_episode.py end to end: one CartPole episode of a random debug model beside its expert's labels."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import torch

BENCH = Path(__file__).resolve().parents[2] / "bench" / "trace_episode.py"


def test_trace_prints_the_episode_and_its_figures(tmp_path):
    from gato.data.collect import collect_task
    from gato.model import GatoModel, get_preset

    data = tmp_path / "data"
    collect_task("control/CartPole-v1", data, episodes=2, random_episodes=2, progress=False)
    torch.manual_seed(0)
    GatoModel(get_preset("debug")).save_pretrained(tmp_path / "ckpt")
    argv = [sys.executable, str(BENCH), "--checkpoint", str(tmp_path / "ckpt"), "--data", str(data)]
    run = subprocess.run(
        [*argv, "--task", "control/CartPole-v1", "--max-steps", "12", "--every", "5", "--history-steps", "0"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    lines = run.stdout.strip().splitlines()
    steps = [int(line.split()[0]) for line in lines if line.split()[0].isdigit()]
    assert steps[:6] == [0, 1, 2, 3, 4, 5] and set(steps) <= {0, 1, 2, 3, 4, 5, 10}
    fig = json.loads(lines[-1])
    assert fig["bench"] == "trace_episode" and 1 <= fig["length"] <= 12
    assert fig["episode_return"] == fig["length"]  # CartPole pays 1 a step
    assert 0.0 <= fig["agreement"] <= 1.0 and "cpu_model" in fig["machine"]
    missing = subprocess.run([*argv, "--task", "control/Acrobot-v1"], capture_output=True, text=True, timeout=120)
    assert missing.returncode != 0 and "--task control/Acrobot-v1: not in --data" in missing.stderr
