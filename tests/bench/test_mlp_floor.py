"""bench/mlp_floor.py: both feature kinds learn CartPole's expert from its stored pairs (so a floor that fails
on another task is the task's), and the last line is the JSON the README's benchmarks expect."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "bench"


def test_mlp_floor_learns_cartpole_and_prints_json(tmp_path):
    from gato.data.collect import collect_task

    collect_task("control/CartPole-v1", tmp_path, episodes=4, seed=0, workers=1, progress=False)
    proc = subprocess.run(
        [
            sys.executable,
            str(BENCH / "mlp_floor.py"),
            "--data",
            str(tmp_path / "control__CartPole-v1"),
            "--features",
            "raw",
            "mu",
            "--iters",
            "400",
            "--episodes",
            "2",
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["bench"] == "mlp_floor" and out["task"] == "control/CartPole-v1" and out["pairs"] == 2000
    assert [r["features"] for r in out["rows"]] == ["raw", "mu"]
    for row in out["rows"]:
        assert row["samples"] == 400 * 256 and len(row["returns"]) == 2
        assert row["mean_return"] > 150  # random play lasts ~25 steps; the LQR expert 500
    bad = subprocess.run(
        [sys.executable, str(BENCH / "mlp_floor.py"), "--data", str(tmp_path / "nope")], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "no card.json" in bad.stderr


def test_mlp_floor_box_heads_run_on_the_paper_bins(tmp_path):
    from gato.data.collect import collect_task

    collect_task("control/Pendulum-v1", tmp_path, episodes=2, seed=0, workers=1, progress=False)
    argv = [sys.executable, str(BENCH / "mlp_floor.py"), "--data", str(tmp_path / "control__Pendulum-v1")]
    argv += ["--head", "regress", "bins", "gauss", "--iters", "30", "--episodes", "1"]
    out = json.loads(
        subprocess.run(argv, capture_output=True, text=True, check=True, timeout=300).stdout.splitlines()[-1]
    )
    assert [r["head"] for r in out["rows"]] == ["regress", "bins", "gauss"]
    for row in out["rows"]:
        assert len(row["returns"]) == 1 and -2000 < row["mean_return"] <= 0  # Pendulum's reward is a cost
    bad = subprocess.run([*argv[:4], "--head", "lookup"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--head" in bad.stderr
