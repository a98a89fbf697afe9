"""Collection: worker processes, timeouts, raising experts, resumability after a kill, CLI exit codes."""

import argparse
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from gato.data.collect import RANDOM_SEED_OFFSET, collect, read_failures
from gato.data.store import load_episodes, read_card


def test_collect_records_hangs_and_errors(toy_provider, tmp_path):
    tasks = ["toy/cartpole", "toy/textgrid", "toy/hang", "toy/raise", "toy/noexpert", "toy/badenv"]
    with pytest.warns(UserWarning, match="toy env cannot be built"):
        summaries = collect(
            tasks, tmp_path, episodes=6, workers=2, seed=10, random_episodes=3, progress=False, shard_episodes=4
        )
    by = {s.task: s for s in summaries}
    for tid in ("toy/cartpole", "toy/textgrid", "toy/hang", "toy/raise"):
        assert by[tid].stored == 6, by[tid]
    assert by["toy/noexpert"].skipped and by["toy/noexpert"].stored == 0
    assert "cannot build" in by["toy/badenv"].error

    # the hanging expert (seed % 4 == 1) was killed after episode_timeout_s; collection went on
    hang = read_failures(tmp_path / "toy__hang")
    assert hang and all(f["kind"] == "timeout" and (f["seed"] % 4) == 1 for f in hang)
    stored = [e.index for e in load_episodes(tmp_path / "toy__hang", apply_filter=False).episodes]
    assert not {f["episode_index"] for f in hang} & set(stored) and len(stored) == 6
    # the raising expert is recorded with its error
    boom = read_failures(tmp_path / "toy__raise")
    assert boom and all(f["kind"] == "error" and "refuses seed" in f["message"] for f in boom)
    assert read_card(tmp_path / "toy__raise")["failures"]["count"] == len(boom)

    card = read_card(tmp_path / "toy__textgrid")
    assert card["random"]["episodes"] == 3 and card["random_return"] == pytest.approx(
        np.mean(card["random"]["returns"])
    )
    assert card["expert_return"] == card["filter"]["expert_return"] and card["success_rate"] == 1.0
    assert card["seeds"]["base"] == 10 and card["collector"]["versions"]["gymnasium"]
    eps = load_episodes(tmp_path / "toy__textgrid", apply_filter=False).episodes
    assert [e.seed for e in eps] == [10 + e.index for e in eps]
    assert isinstance(eps[0].observations["mission"][0], str) and eps[0].observations["view"].shape[1:] == (16, 16, 3)
    assert len(eps[0].observations["pos"]) == eps[0].length + 1  # final observation kept


def test_worker_startup_error_does_not_leak_into_next_task(toy_provider, tmp_path):
    with pytest.warns(UserWarning, match="refuses to be built in a worker"):
        s = collect(
            ["toy/workerfail", "toy/cartpole"], tmp_path, episodes=3, workers=2, random_episodes=0, progress=False
        )
    assert "could not build task 'toy/workerfail'" in s[0].error and s[0].stored == 0
    assert s[1].stored == 3 and not s[1].error
    assert all(len(e.observations[""]) == 61 for e in load_episodes(tmp_path / "toy__cartpole").episodes)


def test_random_seeds_and_rerun_extends(toy_provider, tmp_path):
    collect(["toy/cartpole"], tmp_path, episodes=3, random_episodes=2, progress=False)
    first = load_episodes(tmp_path / "toy__cartpole", apply_filter=False).episodes
    collect(["toy/cartpole"], tmp_path, episodes=5, random_episodes=2, progress=False)
    again = load_episodes(tmp_path / "toy__cartpole", apply_filter=False).episodes
    assert [e.index for e in again] == [0, 1, 2, 3, 4]
    np.testing.assert_array_equal(first[2].observations[""], again[2].observations[""])
    card = read_card(tmp_path / "toy__cartpole")
    assert card["seeds"]["random_episode"] == f"base + {RANDOM_SEED_OFFSET} + i"
    with pytest.raises(ValueError, match="--seed 0"):
        collect(["toy/cartpole"], tmp_path, episodes=6, seed=1, progress=False)


# `gato collect` without `gato.cli` (whose parser imports every command module, torch included: seconds).
RUN_COLLECT = (
    "import argparse, sys; from gato.commands import collect as m; p = argparse.ArgumentParser(); "
    "m.add_arguments(p); sys.exit(m.run(p.parse_args(sys.argv[1:])))"
)


def _gato(args, env, **kw):
    assert args[0] == "collect"
    return subprocess.Popen(
        [sys.executable, "-c", RUN_COLLECT, *args[1:]],
        env=env,
        start_new_session=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        **kw,
    )


def test_killed_collection_resumes(subprocess_env, tmp_path):
    args = [
        "collect",
        "toy/slow",
        "--episodes",
        "16",
        "--out",
        str(tmp_path),
        "--workers",
        "1",
        "--shard-episodes",
        "4",
        "--random-episodes",
        "0",
        "--no-progress",
    ]
    task_dir = tmp_path / "toy__slow"
    proc = _gato(args, subprocess_env)
    try:
        deadline = time.monotonic() + 60
        while not (task_dir / "shard-00000.parquet").exists():
            assert proc.poll() is None, proc.stdout.read()
            assert time.monotonic() < deadline, "no shard after 60 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    first = {p.name: p.read_bytes() for p in task_dir.glob("shard-*.parquet")}
    partial = load_episodes(task_dir, apply_filter=False)
    assert 4 <= partial.total < 16 and not partial.errors  # finished shards survived the kill, no half file
    done = _gato(args + ["--json"], subprocess_env)
    out, _ = done.communicate(timeout=120)
    assert done.returncode == 0, out
    summary = json.loads(out.strip().splitlines()[-1])[0]
    assert summary["stored"] == 16 and summary["new"] == 16 - partial.total
    final = load_episodes(task_dir, apply_filter=False)
    assert [e.index for e in final.episodes] == list(range(16))
    assert not list(task_dir.glob("*.tmp"))
    assert all((task_dir / name).read_bytes() == data for name, data in first.items())  # old shards untouched


def test_cli_exit_code_for_zero_episodes(toy_provider, tmp_path, capsys):
    from gato.commands import collect as cmd

    parser = argparse.ArgumentParser()
    cmd.add_arguments(parser)
    args = ["--episodes", "2", "--out", str(tmp_path), "--workers", "1", "--no-progress"]
    assert cmd.run(parser.parse_args(["toy/noexpert", *args])) == 1  # named explicitly: an error
    assert "no episodes" in capsys.readouterr().err
    assert cmd.run(parser.parse_args(["toy/noexp*", "toy/cartpole", *args])) == 0  # skipped by a glob: fine


def test_noisy_collection_takes_the_expert_return_from_clean_episodes(toy_provider, tmp_path):
    collect(["toy/cartpole"], tmp_path, episodes=3, random_episodes=2, progress=False, noise=0.3)
    card = read_card(tmp_path / "toy__cartpole")
    ref = card["expert_reference"]
    assert card["collector"]["noise"] == 0.3 and ref["episodes"] == 2
    assert card["expert_return"] == pytest.approx(np.mean(ref["returns"]))
    clean = collect(["toy/cartpole"], tmp_path / "clean", episodes=3, random_episodes=2, progress=False)[0]
    stored = load_episodes(tmp_path / "toy__cartpole", apply_filter=False).episodes
    again = load_episodes(tmp_path / "clean" / "toy__cartpole", apply_filter=False).episodes
    assert [e.seed for e in stored] == [e.seed for e in again]  # same initial states, other executed actions
    assert any(not np.array_equal(a.observations[""], b.observations[""]) for a, b in zip(stored, again))
    assert "expert_reference" not in read_card(tmp_path / "clean" / "toy__cartpole") and clean.expert_return
    with pytest.raises(ValueError, match="--noise 0.3"):
        collect(["toy/cartpole"], tmp_path, episodes=4, random_episodes=2, progress=False)
    with pytest.raises(ValueError, match="random_episodes >= 1"):
        collect(["toy/cartpole"], tmp_path / "none", episodes=1, random_episodes=0, progress=False, noise=0.1)
