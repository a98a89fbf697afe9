"""Batched evaluation: isolation of hanging and raising environments, deterministic seeds, videos, Ray."""

from __future__ import annotations

import time

import pytest

from gato.evaluate.policy import TaskContext
from gato.evaluate.runner import EvalTask, evaluate_policy, run_rollouts
from gato.tokenizers.spec import TimestepSpec


def _tasks(ids, timeout_s=None):
    from gato.data.registry import get_task

    out = []
    for tid in ids:
        task = get_task(tid)
        env = task.make_env()
        spec = TimestepSpec(env.observation_space, env.action_space)
        env.close()
        out.append(
            EvalTask(
                tid, TaskContext(spec), task.max_episode_steps, timeout_s or task.episode_timeout_s, task.success_key
            )
        )
    return out


def _summary(results):
    return {k: [(r.status, r.episode_return, r.length, r.seed) for r in v] for k, v in results.items()}


def test_hanging_and_raising_envs_are_recorded_while_the_others_finish(toy_provider, debug_model):
    tasks = _tasks(["toy/Hang-v0", "toy/Raise-v0", "toy/Match-v0", "control/CartPole-v1"], timeout_s=1.5)
    start = time.monotonic()
    res = evaluate_policy(debug_model, tasks, episodes=4, batch_size=6, seed=0)
    assert time.monotonic() - start < 30
    hang = {r.index: r for r in res["toy/Hang-v0"]}
    assert [hang[i].status for i in range(4)] == ["ok", "timeout", "ok", "timeout"]  # odd seeds hang
    assert "timeout_s=1.5" in hang[1].error and hang[1].length == 2
    raised = {r.index: r for r in res["toy/Raise-v0"]}
    assert [raised[i].status for i in range(4)] == ["error", "ok", "ok", "error"]  # seeds 0 and 3 raise
    assert "RuntimeError: toy failure on seed 3" in raised[3].error
    assert all(r.status == "ok" and r.length == 6 for r in res["toy/Match-v0"])
    assert all(r.status == "ok" and r.length >= 1 for r in res["control/CartPole-v1"])
    assert [r.seed for r in res["control/CartPole-v1"]] == [0, 1, 2, 3]


def test_results_do_not_depend_on_the_batch_size(toy_provider, debug_model):
    tasks = _tasks(["toy/Match-v0", "control/CartPole-v1"])
    one = evaluate_policy(debug_model, tasks, episodes=3, batch_size=1, seed=10)
    many = evaluate_policy(debug_model, tasks, episodes=3, batch_size=5, seed=10)
    assert _summary(one) == _summary(many)


def test_tasks_with_long_steps_step_in_a_group_of_their_own(toy_provider, debug_model, monkeypatch):
    """With CartPole's 4 observation tokens counted as long (Match has 3), the two step in separate policies,
    each with a row per slot (every slot serves both), and every episode is the one of a single group."""
    from gato.evaluate import runner

    tasks = _tasks(["toy/Match-v0", "control/CartPole-v1"])
    assert len({runner.group_key(t) for t in tasks}) == 1
    one = evaluate_policy(debug_model, tasks, episodes=3, batch_size=4, seed=10)
    monkeypatch.setattr(runner, "LONG_STEP_TOKENS", 4)
    assert sorted(runner.group_key(t) for t in tasks) == [(False, False), (False, True)]
    built, policy = [], runner.BatchedPolicy
    monkeypatch.setattr(runner, "BatchedPolicy", lambda *a, **k: built.append(sorted(a[1])) or policy(*a, **k))
    two = evaluate_policy(debug_model, tasks, episodes=3, batch_size=4, seed=10)
    assert built == [["toy/Match-v0"], ["control/CartPole-v1"]]
    assert _summary(one) == _summary(two)


def test_mixed_parallel_and_autoregressive_tasks(toy_provider, zero_action_model):
    """Tasks with and without parallel sampling run side by side (one policy group each); on a model with
    zeroed action inputs both samplers are the same function, so the results must not change."""
    import dataclasses

    ar = _tasks(["toy/Match-v0", "control/Pendulum-v1"])
    mixed = [ar[0], dataclasses.replace(ar[1], parallel_actions=True)]
    a = evaluate_policy(zero_action_model, ar, episodes=2, batch_size=3, seed=4)
    b = evaluate_policy(zero_action_model, mixed, episodes=2, batch_size=3, seed=4)
    assert _summary(a) == _summary(b)
    assert all(r.status == "ok" and r.length == 200 for r in b["control/Pendulum-v1"])


def test_episodes_sharing_a_killed_worker_are_rerun(toy_provider, debug_model):
    tasks = _tasks(["toy/Hang-v0", "toy/Match-v0"], timeout_s=1.0)
    res = evaluate_policy(debug_model, tasks, episodes=3, batch_size=4, envs_per_worker=2, seed=0)
    statuses = {k: [r.status for r in v] for k, v in res.items()}
    assert statuses == {"toy/Hang-v0": ["ok", "timeout", "ok"], "toy/Match-v0": ["ok", "ok", "ok"]}


def test_reference_rollouts(toy_provider):
    expert = run_rollouts(["toy/Match-v0"], "expert", episodes=3, num_envs=2)["toy/Match-v0"]
    assert [(r.status, r.episode_return, r.success) for r in expert] == [("ok", 6.0, True)] * 3
    hang = run_rollouts(["toy/Hang-v0"], "random", episodes=2, num_envs=2, timeout_s=1.0)["toy/Hang-v0"]
    assert [r.status for r in hang] == ["ok", "timeout"]


def test_reference_rollouts_skip_the_episodes_already_done(toy_provider):
    seen = []
    full = run_rollouts(["toy/Match-v0"], "random", episodes=3, num_envs=2, on_episode=seen.append)["toy/Match-v0"]
    assert sorted(r.index for r in seen) == [0, 1, 2]
    seen.clear()
    again = run_rollouts(
        ["toy/Match-v0"],
        "random",
        episodes=3,
        num_envs=2,
        on_episode=seen.append,
        done={"toy/Match-v0": [full[2], full[0]]},
    )["toy/Match-v0"]
    assert [r.index for r in seen] == [1]  # only the missing episode ran
    assert [r.to_dict() for r in again] == [r.to_dict() for r in full]
    seen.clear()
    run_rollouts(["toy/Match-v0"], "random", episodes=3, on_episode=seen.append, done={"toy/Match-v0": full})
    assert seen == []  # nothing left: no pool is started either


def test_torch_experts_in_forked_workers_after_the_parent_used_its_threads(toy_provider):
    """A forked env worker inherits no OpenMP threads: without setting torch to one thread there, an expert's
    first parallel op (a kept Atari expert's conv in a reference rollout) waits forever."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        torch.nn.functional.conv2d(torch.ones(8, 4, 84, 84), torch.ones(32, 4, 8, 8), stride=4)  # start the pool
        res = run_rollouts(["toy/TorchExpert-v0"], "expert", episodes=2, num_envs=2)["toy/TorchExpert-v0"]
    finally:
        torch.set_num_threads(threads)
    assert [r.status for r in res] == ["ok", "ok"] and all(r.episode_return == 6.0 for r in res)


def test_videos_of_the_first_episodes(toy_provider, debug_model, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    res = evaluate_policy(
        debug_model, _tasks(["toy/Match-v0"]), episodes=2, batch_size=2, video_episodes=1, video_dir=tmp_path
    )
    eps = res["toy/Match-v0"]
    assert eps[0].video is not None and eps[1].video is None
    assert (tmp_path / "toy__Match-v0__ep000.mp4").stat().st_size > 0


@pytest.mark.slow
def test_ray_backend_matches_the_process_backend(toy_provider, debug_model):
    pytest.importorskip("ray")  # measured: ~25 s here (ray.init dominates), hence slow
    import ray

    tasks = _tasks(["toy/Hang-v0", "toy/Raise-v0", "toy/Match-v0"], timeout_s=1.5)
    local = evaluate_policy(debug_model, tasks, episodes=4, batch_size=4, seed=0)
    ray.init(num_cpus=2, include_dashboard=False, logging_level="ERROR")
    try:
        remote = evaluate_policy(debug_model, tasks, episodes=4, batch_size=4, seed=0, backend="ray")
    finally:
        ray.shutdown()
    assert _summary(remote) == _summary(local)


def test_a_deadline_cuts_every_task_alike_and_scores_only_whole_episodes(toy_provider, debug_model, monkeypatch):
    from gato.evaluate import runner

    tasks = _tasks(["toy/Match-v0", "toy/TorchExpert-v0"])
    rounds = iter(range(10**6))
    monkeypatch.setattr(runner, "_clock", lambda: next(rounds))  # one tick before the loop, one per round
    # a 6-step episode finishes in round 7 (its reset's reply, then 6 steps), so a deadline at 7.5 lets the
    # first round's episodes finish and cuts the next ones, which have just been reset
    res = evaluate_policy(debug_model, tasks, episodes=4, batch_size=2, seed=0, deadline=7.5)
    # round by round: episode 0 of both tasks ran first (task by task, Match would have had episodes 0 and 1)
    assert {k: [(r.index, r.status, r.length) for r in v] for k, v in res.items()} == {
        "toy/Match-v0": [(0, "ok", 6)],
        "toy/TorchExpert-v0": [(0, "ok", 6)],
    }
    full = evaluate_policy(debug_model, tasks, episodes=4, batch_size=2, seed=0)
    assert _summary(full)["toy/Match-v0"][0] == _summary(res)["toy/Match-v0"][0]  # the kept episode is the same
    monkeypatch.setattr(runner, "_clock", lambda: 10**9)
    start = time.monotonic()
    gone = evaluate_policy(debug_model, tasks, episodes=4, batch_size=2, seed=0, deadline=0.0)
    assert gone == {"toy/Match-v0": [], "toy/TorchExpert-v0": []} and time.monotonic() - start < 30


def test_a_cut_task_keeps_the_episodes_below_the_first_it_did_not_finish(toy_provider, debug_model, monkeypatch):
    """Short episodes finish first: scoring those past a cut episode would bias a task towards them."""
    from gato.evaluate import runner

    tasks = _tasks(["toy/Match-v0", "control/CartPole-v1"])  # CartPole's episodes vary in length (8 to 10 steps)
    full = _summary(evaluate_policy(debug_model, tasks, episodes=6, batch_size=12, seed=0))
    dropped = 0
    for deadline in range(3, 13):
        rounds, seen = iter(range(10**6)), []
        monkeypatch.setattr(runner, "_clock", lambda rounds=rounds: next(rounds))
        res = evaluate_policy(
            debug_model, tasks, episodes=6, batch_size=12, seed=0, deadline=deadline + 0.5, on_episode=seen.append
        )
        for tid, eps in res.items():
            assert [r.index for r in eps] == list(range(len(eps)))  # a prefix of the episodes
            assert _summary(res)[tid] == full[tid][: len(eps)]  # the same episodes as the full run's first ones
        dropped += len(seen) - sum(len(v) for v in res.values())
    assert dropped > 0  # some cut left a finished episode past an unfinished one, and it was not scored
