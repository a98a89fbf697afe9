"""The worker scheduler behind collection and evaluation (gato.utils.processes): env builds once per slot,
budgets that charge only the workers' time, timeouts and dead workers that restart a worker and hand back
the jobs that lived on it, on a scripted pool and on real processes."""

from __future__ import annotations

import os
import time

import pytest

from gato.utils.processes import ProcessPool, Scheduler


class ScriptedPool:
    """``num_workers`` workers of ``group`` slots; ``behave(slot, op, args)`` gives each message's reply
    (None: the worker hangs on it), answered on the next poll."""

    def __init__(self, num_workers, group, behave):
        self.group_size, self.num_slots, self.behave = group, num_workers * group, behave
        self.sent, self.replies, self.restarts = [], [], []

    def worker_of(self, slot):
        return slot // self.group_size

    def send(self, slot, op, *args):
        self.sent.append((slot, op, *args))
        reply = self.behave(slot, op, args)
        if reply is not None:
            self.replies.append(reply)

    def poll(self, timeout):
        out, self.replies = self.replies, []
        if not out:
            time.sleep(max(0.0, min(timeout, 0.5)))
        return out

    def restart(self, w):
        self.restarts.append(w)
        return []


def ok(slot, op, args):
    return ("ok", slot, (op, *args))


def drain(sched, handle=None):
    events = []
    while sched.busy():
        for ev in sched.wait():
            events.append(ev)
            if ev.status == "ok" and (handle is None or handle(ev)):
                sched.release(ev.slot)
    return events


def test_the_env_is_built_once_per_slot_and_again_after_an_error():
    pool = ScriptedPool(1, 2, lambda s, op, a: ("error", s, "ValueError: no", "tb") if a == ("bad",) else ok(s, op, a))
    sched = Scheduler(pool, startup_s=5)
    sched.start(0, "a", ("task", False), "run", 1, limit_s=1)
    sched.start(1, "b", ("task", False), "run", 2, limit_s=1)
    assert [ev.payload for ev in drain(sched)] == [("run", 1), ("run", 2)]
    sched.start(0, "c", ("task", False), "run", 3, limit_s=1)  # built: no prepare
    sched.start(1, "d", ("other", False), "run", 4, limit_s=1)  # another env: prepared first
    drain(sched)
    sched.start(0, "e", ("task", False), "run", "bad", limit_s=1)
    (err,) = drain(sched)
    assert (err.status, err.job, err.message, err.traceback, err.phase) == ("error", "e", "ValueError: no", "tb", "run")
    sched.start(0, "f", ("task", False), "run", 5, limit_s=1)  # the error dropped the env
    drain(sched)
    assert [m for m in pool.sent if m[1] == "prepare"] == [
        (0, "prepare", "task", False),
        (1, "prepare", "task", False),
        (1, "prepare", "other", False),
        (0, "prepare", "task", False),
    ]
    assert sched.free() == [0, 1] and not pool.restarts


def test_a_timeout_restarts_the_worker_and_hands_back_its_other_jobs():
    pool = ScriptedPool(2, 2, lambda s, op, a: None if a == ("hang",) else ok(s, op, a))
    sched = Scheduler(pool, startup_s=5)
    sched.start(0, "hangs", ("t", False), "run", "hang", limit_s=0.3)
    sched.start(1, "neighbour", ("t", False), "run", "fine", limit_s=10)
    sched.start(2, "elsewhere", ("t", False), "run", "fine", limit_s=10)
    start = time.monotonic()
    events = drain(sched, handle=lambda ev: ev.job != "neighbour")  # the neighbour stays on its slot
    assert 0.3 <= time.monotonic() - start < 3
    assert [(ev.status, ev.job) for ev in events] == [
        ("ok", "neighbour"),
        ("ok", "elsewhere"),
        ("timeout", "hangs"),
        ("lost", "neighbour"),
    ]
    assert events[2].spent_s == 0.3 and events[2].phase == "run" and pool.restarts == [0]
    assert sched.free() == [0, 1, 2, 3] and sched.built == {2: ("t", False)}  # worker 0's envs went with it


def test_a_dead_worker_loses_only_the_jobs_still_on_it():
    def behave(s, op, a):
        if a == ("crash",):
            return ("died", s, "worker process died (exit code 3)")
        return ok(s, op, a)

    pool = ScriptedPool(1, 3, behave)
    sched = Scheduler(pool, startup_s=5)
    for s in range(3):
        sched.start(s, "warm-up", ("t", False), "run", "warm", limit_s=10)
    drain(sched)  # every slot's env is built
    sched.start(0, "finished", ("t", False), "run", "x", limit_s=10)
    sched.start(2, "waiting", ("t", False), "run", "y", limit_s=10)
    sched.start(1, "crash", ("t", False), "run", "crash", limit_s=10)  # answered after the other two
    events = drain(sched, handle=lambda ev: ev.job == "finished")
    assert [(ev.status, ev.job) for ev in events] == [
        ("ok", "finished"),
        ("ok", "waiting"),
        ("died", "crash"),
        ("lost", "waiting"),
    ]
    assert events[2].message == "worker process died (exit code 3)" and sched.built == {}


def test_the_budget_charges_the_workers_time_only():
    pool = ScriptedPool(1, 1, ok)
    sched = Scheduler(pool, startup_s=5)
    sched.start(0, "job", ("t", False), "step", limit_s=0.2)
    for _ in range(4):
        (ev,) = drain(sched, handle=lambda ev: False)
        assert ev.status == "ok" and ev.spent_s < 0.2
        time.sleep(0.1)  # the parent's own work (a batched forward): not charged
        sched.send(0, "step")
    assert drain(sched)[0].status == "ok"


def _echo_worker(conn):
    from gato.utils.processes import init_worker, serve

    class Handler:
        def handle(self, msg):
            op, slot = msg[0], msg[1]
            if op == "exit":
                os._exit(3)
            if op == "hang":
                time.sleep(3600)
            return ("ok", slot, (op, os.getpid()))

        def close(self):
            pass

    init_worker()
    serve(conn, Handler())


@pytest.mark.skipif("fork" not in __import__("multiprocessing").get_all_start_methods(), reason="needs fork")
def test_real_worker_processes_die_hang_and_are_replaced():
    with ProcessPool(_echo_worker, 2, 1, start_method="fork", name="gato-test") as pool:
        sched = Scheduler(pool, startup_s=30)
        sched.start(0, "dies", ("t",), "exit", limit_s=30)
        sched.start(1, "hangs", ("t",), "hang", limit_s=1.0)
        events = drain(sched)
        assert [(ev.status, ev.job) for ev in events] == [("died", "dies"), ("timeout", "hangs")]
        assert events[0].message == "worker process died (exit code 3)"
        sched.start(0, "after", ("t",), "ping", limit_s=30)
        sched.start(1, "after", ("t",), "ping", limit_s=30)
        pids = {ev.payload[1] for ev in drain(sched)}
        assert len(pids) == 2 and os.getpid() not in pids  # both replaced workers answer
