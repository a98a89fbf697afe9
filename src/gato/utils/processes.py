"""Worker processes and the one scheduler behind collection (:mod:`gato.data.workers`, §3.1) and
evaluation (:mod:`gato.evaluate.workers`, :mod:`gato.evaluate.runner`, §4.1).

Both run code that may hang where it cannot be interrupted (an expert's planner, an environment), in child
processes that talk to the parent over one duplex pipe. The plumbing here starts such a worker, sets it up
to die with its parent and leave Ctrl-C to the parent, reads its messages until ``("stop", ...)`` or a
closed pipe, and stops it (politely when it is idle, by ``SIGKILL`` otherwise). :class:`ProcessPool` holds
a few such workers, each serving a few slots; :class:`Scheduler` runs jobs on the slots of any pool with
that interface (the Ray actors of :mod:`gato.evaluate.ray_backend` too): it builds a slot's environment
before its first job, charges each job's messages to the job's wall-clock budget, kills and restarts a
worker whose job outlives it or that dies, and hands back the jobs that lived there so they can run again.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import wait


def set_parent_death_signal() -> None:
    """Linux: the calling process gets ``SIGKILL`` when its parent dies, so a parent killed with ``SIGKILL``
    leaves no orphan stuck in a hanging expert or environment. A no-op where ``prctl`` is unavailable."""
    try:
        import ctypes

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def init_worker() -> None:
    """First call of a worker's main function: die with the parent; ignore ``SIGINT`` (Ctrl-C is the
    parent's to handle: it stops or kills its workers itself)."""
    set_parent_death_signal()
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def messages(conn) -> Iterator[tuple]:
    """The messages a worker receives on ``conn``, until a ``("stop", ...)`` message or the parent's end of
    the pipe closes (``EOFError``/``OSError``)."""
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "stop":
            return
        yield msg


def start_worker(ctx, target: Callable, *, name: str | None = None):
    """Start daemon process ``target(child_conn)`` in multiprocessing context ``ctx``; returns
    ``(process, parent_conn)``. The parent's copy of the child's end is closed, so the parent sees ``EOFError``
    once the worker exits."""
    parent, child = ctx.Pipe(duplex=True)
    proc = ctx.Process(target=target, args=(child,), daemon=True, name=name)
    proc.start()
    child.close()
    return proc, parent


def stop_worker(proc, conn, stop_message: tuple | None = None) -> None:
    """Stop a worker started by :func:`start_worker`: send ``stop_message`` (when given and the worker is
    alive) and wait up to 2 s for it to exit, then ``SIGKILL`` it if still alive, reap it and close ``conn``.
    Pass ``stop_message`` only for an idle worker: a busy one would answer its current message first."""
    if stop_message is not None:
        try:
            if proc.is_alive():
                conn.send(stop_message)
                proc.join(2)
        except (OSError, BrokenPipeError):
            pass
    if proc.is_alive():
        proc.kill()
    proc.join(5)
    conn.close()


def serve(conn, handler) -> None:
    """A worker's loop: answer every message with ``handler.handle(msg)`` until stopped, then
    ``handler.close()``."""
    for msg in messages(conn):
        conn.send(handler.handle(msg))
    handler.close()


class ProcessPool:
    """``num_workers`` processes running ``target(conn)`` (a module-level function, which ``spawn`` pickles),
    of ``slots_per_worker`` slots each: global slot ``s`` lives in worker ``s // slots_per_worker``. Message
    ``(op, local slot, *args)`` gets one reply ``(status, local slot, ...)``; a worker answers in order."""

    def __init__(
        self,
        target: Callable,
        num_workers: int,
        slots_per_worker: int = 1,
        *,
        start_method: str = "spawn",
        name: str = "gato-worker",
    ):
        if num_workers < 1 or slots_per_worker < 1:
            raise ValueError(f"num_workers={num_workers} and slots_per_worker={slots_per_worker} must be >= 1")
        import multiprocessing as mp

        self.ctx = mp.get_context(start_method)
        self.target, self.name = target, name
        self.group_size = slots_per_worker
        self.num_slots = num_workers * slots_per_worker
        self.procs: list = [None] * num_workers
        self.conns: list = [None] * num_workers
        self.inflight: list[list[int]] = [[] for _ in range(num_workers)]  # local slots awaiting a reply
        for w in range(num_workers):
            self._start(w)

    def _start(self, w: int) -> None:
        proc, parent = start_worker(self.ctx, self.target, name=f"{self.name}-{w}")
        self.procs[w], self.conns[w], self.inflight[w] = proc, parent, []

    def worker_of(self, slot: int) -> int:
        return slot // self.group_size

    def send(self, slot: int, op: str, *args) -> None:
        w, local = divmod(slot, self.group_size)
        self.conns[w].send((op, local, *args))
        self.inflight[w].append(local)

    def poll(self, timeout: float) -> list[tuple]:
        """Replies ready within ``timeout`` s: ``(status, slot, ...)`` with status ``ok``, ``error``,
        ``died`` (the slot whose message the worker was handling when it exited; it is restarted) or
        ``lost`` (a later message queued on that worker, never handled)."""
        busy = [w for w in range(len(self.conns)) if self.inflight[w]]
        if not busy:
            return []
        ready = wait([self.conns[w] for w in busy], timeout=max(0.0, timeout))
        out = []
        for w in busy:
            if self.conns[w] not in ready:
                continue
            try:
                while self.inflight[w] and self.conns[w].poll():
                    status, local, *rest = self.conns[w].recv()
                    self.inflight[w].remove(local)
                    out.append((status, w * self.group_size + local, *rest))
            except (EOFError, OSError):
                self.procs[w].join(1)
                code = self.procs[w].exitcode
                lost = self.restart(w)
                if lost:  # the worker was handling its first in-flight message when it died
                    out.append(("died", lost[0], f"worker process died (exit code {code})"))
                    out += [("lost", slot) for slot in lost[1:]]
        return out

    def restart(self, w: int) -> list[int]:
        """Kill worker ``w`` and start a new one; returns the global slots that were in flight on it."""
        lost = [w * self.group_size + s for s in self.inflight[w]]
        stop_worker(self.procs[w], self.conns[w])
        self._start(w)
        return lost

    def close(self) -> None:
        for w, (proc, conn) in enumerate(zip(self.procs, self.conns)):
            stop_worker(proc, conn, None if self.inflight[w] else ("stop", -1))
        self.procs, self.conns = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class _Held:
    """A job on a slot: the env it needs (``prepare``: the arguments of its ``"prepare"`` message), its budget,
    the message it waits on and the wall-clock time its messages took so far."""

    job: object
    prepare: tuple
    limit_s: float
    pending: tuple | None = None  # the job's first message, sent once the env is built
    phase: str = ""
    sent_at: float = 0.0
    awaiting: bool = False
    spent_s: float = 0.0


@dataclass(frozen=True)
class Event:
    """What became of a job's message (see :meth:`Scheduler.wait`).

    ``status``: ``ok`` (``payload`` is the reply; the job keeps its slot until :meth:`Scheduler.release`),
    ``error`` (``message`` ``"Type: text"`` and ``traceback``), ``timeout`` (the job outlived its budget, or
    building its env outlived ``startup_s``), ``died`` (its worker exited; ``message``) or ``lost`` (its
    worker was restarted for another job: run it again from scratch). All but ``ok`` free the slot. ``phase``
    is the op of the message (``"prepare"`` while the env was being built); ``spent_s`` the job's charged time.
    """

    status: str
    slot: int
    job: object
    phase: str
    payload: object = None
    message: str | None = None
    traceback: str = ""
    spent_s: float = 0.0


class Scheduler:
    """Jobs on the slots of ``pool`` (``num_slots``, ``send``, ``poll``, ``restart``, ``worker_of``).

    :meth:`start` puts a job on a free slot: a ``("prepare", *prepare)`` message first unless the slot's env
    was built with those arguments (a worker keeps it between jobs; an error or a restart loses it), then the
    job's first message; :meth:`send` sends it more. A job's budget ``limit_s`` bounds the wall-clock time of
    its messages, from dispatch to reply, summed over the job (so time spent between them, in the parent's
    batched policy, is not charged); building the env has ``startup_s`` of its own. A worker whose job
    outlives its budget is killed and restarted, as is one that dies; the other jobs on its slots come back
    ``lost``, to run again from scratch (their seeds, hence their results, are theirs alone).
    """

    def __init__(self, pool, startup_s: float):
        self.pool, self.startup_s = pool, float(startup_s)
        self.held: dict[int, _Held] = {}
        self.built: dict[int, tuple] = {}  # slot -> the prepare arguments of the env it holds

    def free(self) -> list[int]:
        return [s for s in range(self.pool.num_slots) if s not in self.held]

    def busy(self) -> bool:
        """Whether some job waits on a reply."""
        return any(h.awaiting for h in self.held.values())

    def awaiting(self, slot: int) -> bool:
        return slot in self.held and self.held[slot].awaiting

    def start(self, slot: int, job, prepare: tuple, op: str, *args, limit_s: float) -> None:
        """Put ``job`` on free ``slot`` and send it ``(op, *args)``, after building its env if needed."""
        if slot in self.held:
            raise ValueError(f"slot {slot} already holds a job")
        h = self.held[slot] = _Held(job, tuple(prepare), float(limit_s))
        if self.built.get(slot) == h.prepare:
            self._send(slot, op, *args)
        else:
            h.pending = (op, *args)
            self._send(slot, "prepare", *h.prepare)

    def send(self, slot: int, op: str, *args) -> None:
        """The job on ``slot`` (not waiting on a reply) sends ``(op, *args)``, charged to its budget."""
        if slot not in self.held or self.held[slot].awaiting:
            raise ValueError(f"slot {slot} holds no job ready for a message")
        self._send(slot, op, *args)

    def release(self, slot: int):
        """Free ``slot`` (its job finished); returns the job."""
        return self.held.pop(slot).job

    def _send(self, slot: int, op: str, *args) -> None:
        h = self.held[slot]
        h.phase, h.sent_at, h.awaiting = op, time.monotonic(), True
        self.pool.send(slot, op, *args)

    def _deadline(self, h: _Held) -> float:
        if h.phase == "prepare":
            return h.sent_at + self.startup_s
        return h.sent_at + h.limit_s - h.spent_s

    def wait(self) -> Iterator[Event]:
        """The events of the replies that arrive before the earliest deadline, then of the jobs past theirs.

        A generator: handle each event (release a finished job) before asking for the next, since a later
        reply may restart a worker, and only the jobs still on its slots are ``lost``."""
        waiting = [s for s, h in self.held.items() if h.awaiting]
        if not waiting:
            return
        timeout = min(self._deadline(self.held[s]) for s in waiting) - time.monotonic()
        for status, slot, *rest in self.pool.poll(timeout):
            h = self.held.get(slot)
            if status == "lost" or h is None or not h.awaiting:
                continue  # a job lost with its worker is reported from ``held`` when the worker dies
            h.awaiting = False
            if h.phase != "prepare":
                h.spent_s += time.monotonic() - h.sent_at
            if status == "ok" and h.phase == "prepare":
                self.built[slot] = h.prepare
                op, h.pending = h.pending, None
                self._send(slot, *op)
            elif status == "ok":
                yield Event("ok", slot, h.job, h.phase, rest[0], spent_s=h.spent_s)
            elif status == "error":
                self.built.pop(slot, None)
                del self.held[slot]
                yield Event("error", slot, h.job, h.phase, message=rest[0], traceback=rest[1], spent_s=h.spent_s)
            else:  # died: the pool has restarted the worker
                yield from self._lose(slot, "died", rest[0])
        now = time.monotonic()
        for slot in waiting:
            h = self.held.get(slot)
            if h is not None and h.awaiting and now > self._deadline(h):
                self.pool.restart(self.pool.worker_of(slot))
                if h.phase != "prepare":
                    h.spent_s = h.limit_s
                yield from self._lose(slot, "timeout", None)

    def _lose(self, culprit: int, status: str, message: str | None) -> list[Event]:
        """The culprit's worker was restarted: ``status`` for the culprit's job, ``lost`` for the others on
        that worker's slots, whose envs went with it."""
        w = self.pool.worker_of(culprit)
        for s in [s for s in self.built if self.pool.worker_of(s) == w]:
            del self.built[s]
        out = []
        for s in [culprit] + sorted(s for s in self.held if s != culprit and self.pool.worker_of(s) == w):
            h = self.held.pop(s)
            mine = s == culprit
            out.append(
                Event(
                    status if mine else "lost", s, h.job, h.phase, message=message if mine else None, spent_s=h.spent_s
                )
            )
        return out
