"""A pool of local worker processes for the batch engine (``backends``): one pipe per worker,
runs handed out by ``backends.Schedule`` (a group stays on its worker), rows sent back as runs
finish.

Workers are forked from a forkserver (no threads of the driver are inherited) and die with the
driver: each holds the read end of a pipe that only the driver can write, and exits when it
closes. A worker that dies (SIGKILL, out of memory) has its run recorded as lost (a failure
record that ``--resume`` runs again); a replacement goes on with the rest of its group.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import signal
import threading
import traceback
from collections.abc import Iterator
from multiprocessing.connection import wait
from pathlib import Path

from .backends import Schedule, WorkerError, groups, pickled
from .runfolder import run_staged, write_failed
from .threads import limit_threads, share


class Pool:
    """``workers`` local processes (``preload``: modules the forkserver imports once, so that
    a worker, or a replacement, starts without importing them again)."""

    def __init__(self, workers: int, preload: tuple[str, ...] = ("scenarios.runfolder",)):
        self.workers, self.preload = workers, preload
        self.threads = share(workers)              # BLAS / OpenMP threads per worker

    def run(self, tasks: list, execute, out: Path, rerun: str) -> Iterator[tuple[int, dict]]:
        blob = pickled(execute)
        schedule = Schedule(groups(tasks, self.workers))
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(list(self.preload) + [_module(execute)])
        slots = []
        try:
            for _ in range(min(self.workers, len(tasks))):
                slots.append(_Slot(ctx, blob, out, rerun, self.threads))
            busy = {s for s in slots if s.give(schedule)}          # a run in flight each
            while busy:
                ready = wait([s.conn for s in busy] + [s.proc.sentinel for s in busy])
                for slot in [s for s in busy if s.conn in ready or s.proc.sentinel in ready]:
                    busy.remove(slot)
                    i, row, alive = slot.collect()
                    yield i, row
                    if not alive and schedule.pending(slot):
                        slots[slots.index(slot)] = slot = slot.replace(schedule)
                    if alive or slot.proc.is_alive():
                        if slot.give(schedule):
                            busy.add(slot)
        finally:
            for slot in slots:
                slot.stop()


class _Slot:
    """One worker process, the run it is on, and its pipes."""

    def __init__(self, ctx, blob: bytes, out: Path, rerun: str, threads: int):
        self.ctx, self.blob, self.out, self.rerun = ctx, blob, Path(out), rerun
        self.threads = threads
        self.conn, child = ctx.Pipe()
        alive_r, self._alive_w = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=_worker, daemon=True,
                                args=(child, alive_r, blob, str(out), rerun, threads))
        self.proc.start()
        child.close()
        alive_r.close()
        self.task = None                                # (plan index, Planned) in progress

    def give(self, schedule: Schedule) -> bool:
        """Send the worker its next run; False when there is none."""
        nxt = schedule.take(self)
        if nxt is None:
            self.task = None
            return False
        i, planned, fresh = nxt
        self.task = (i, planned)
        try:
            self.conn.send((i, planned, fresh))
        except OSError:                   # it died just now: collect() records the run lost
            pass
        return True

    def collect(self) -> tuple[int, dict, bool]:
        """(plan index, row, whether the worker lives) of the finished or lost run."""
        i, planned = self.task
        try:
            kind, _, payload = self.conn.recv()
        except (EOFError, ConnectionError):
            self.proc.join()
            code = self.proc.exitcode
            why = f"killed by signal {-code}" if code is not None and code < 0 else \
                f"exit code {code}"
            return i, write_failed(self.out / planned.name, planned,
                                   f"worker died ({why})", lost=True), False
        if kind == "error":
            raise WorkerError(f"run {planned.name} raised in a worker:\n{payload}")
        return i, payload, True

    def replace(self, schedule: Schedule) -> _Slot:
        """A new worker that goes on with this one's group."""
        new = _Slot(self.ctx, self.blob, self.out, self.rerun, self.threads)
        schedule.hand_over(self, new)
        return new

    def stop(self) -> None:
        """End the worker (its run in progress, if any, is lost and its staging removed by
        the next batch into the folder) and close the pipes."""
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join()
        self.conn.close()
        self._alive_w.close()


def _worker(conn, alive, blob: bytes, out: str, rerun: str, threads: int) -> None:
    """Run what the driver sends until it goes away; a fresh executor per group of a share;
    BLAS and OpenMP held to ``threads`` (``scenarios.threads``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)        # the driver decides on Ctrl-C
    limit_threads(threads)
    threading.Thread(target=_exit_with_driver, args=(alive,), daemon=True).start()
    execute = None
    while True:
        try:
            i, planned, fresh = conn.recv()
        except EOFError:
            return
        if fresh or execute is None:
            execute = pickle.loads(blob)
        try:
            conn.send(("row", i, run_staged(planned, Path(out), execute, rerun)))
        except Exception:
            conn.send(("error", i, traceback.format_exc()))
            return


def _exit_with_driver(alive) -> None:
    """Block until the driver's end of ``alive`` closes (it died or finished), then exit at
    once: a run in progress is abandoned in its staging folder."""
    try:
        alive.recv()
    except (EOFError, OSError):
        pass
    os._exit(0)


def _module(execute) -> str:
    """The module that makes the executor (a ``backends.Made``'s maker), for preloading."""
    make = getattr(execute, "make", execute)
    return getattr(make, "__module__", None) or type(execute).__module__
