"""bench/action_latency.py: the three modes time the same policy and print one JSON object last; --profile
names where a mode's time goes; --device cuda without a GPU says it could not run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench" / "action_latency.py"


def test_action_latency_reports_every_mode_and_profiles_one():
    argv = [sys.executable, str(BENCH), "--preset", "debug", "--max-context", "256", "--steps", "4"]
    proc = subprocess.run(
        [*argv, "--precision", "fp32", "--profile", "kv_cache"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["bench"] == "action_latency" and out["precision"] == "fp32" and out["machine"]["cpu_count"] >= 1
    assert set(out["results"]) == {"full_recompute", "kv_cache", "parallel"}
    assert all(r["all"]["n"] >= 1 for r in out["results"].values())
    assert "--profile kv_cache" in proc.stderr and "tottime" in proc.stderr
    bad = subprocess.run([*argv, "--profile", "nope"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--profile" in bad.stderr


def test_action_latency_counts_a_summary_only_window_in_the_tokens_the_trunk_sees():
    argv = [sys.executable, str(BENCH), "--preset", "tiny", "--max-context", "128", "--steps", "3", "--summary-only"]
    proc = subprocess.run(
        [*argv, "--precision", "fp32", "--full-steps", "1"], capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert out["summary_only"] is True and out["step_tokens"] == 5  # '|' and 4 action tokens of 44
    assert 64 - 5 < out["prompt_tokens"] <= 64  # half the window, counted the same way
    assert all(r["all"]["n"] == 3 for name, r in out["results"].items() if name != "full_recompute")


@pytest.mark.skipif(__import__("torch").cuda.is_available(), reason="a GPU is present")
def test_action_latency_says_it_cannot_run_without_cuda():
    proc = subprocess.run([sys.executable, str(BENCH), "--device", "cuda"], capture_output=True, text=True)
    assert proc.returncode == 1 and "no CUDA device" in proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1])["ran"] is False
