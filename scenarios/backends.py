"""Where a batch's runs execute: in this process (``Serial``), in a pool of local worker
processes (``scenarios.pool.Pool``, the CLI's default) or on Ray (``scenarios.raycluster.Ray``:
a local Ray or an existing cluster); ``scenarios.choose`` makes the CLI's. A backend's
``run(tasks, execute, out, rerun)`` takes (plan index, ``batch.Planned``) pairs and yields
(plan index, table row) as runs finish.

Sharing: runs with equal ``Planned.share`` keys (the registration runs of one eye, OCT and seed,
which share the scene, the OCT volume and the dense iiOCT scans) form a group that one worker
runs in plan order, with a fresh copy of the executor (a ``Made``) per group, so that a
worker's caches (the ``Acquirer``) make each product once and hold one group's products at a
time; runs without a key are groups of one that use the worker's standing copy. On workers,
groups start largest first, and with fewer groups than workers the largest are halved until
every worker has one (an idle core costs more than one more acquisition). Workers write
their runs' folders themselves (``runfolder.run_staged``): a finished run is on disk whatever
happens to the driver.
"""

from __future__ import annotations

import os
import pickle
from collections import deque
from collections.abc import Iterator
from pathlib import Path

from .errors import ConfigurationError
from .runfolder import run_staged


class WorkerError(RuntimeError):
    """An exception other than a run error raised by a run in a worker (a bug: the batch
    stops, as it would in one process); the message holds the worker's traceback."""


class Made:
    """A picklable executor: ``make(**kwargs)`` (a module-level function returning an
    executor) is called in the process that first runs it, so every copy sent to a worker, and
    every group's copy, builds its own (e.g. its own Acquirer)."""

    def __init__(self, make, **kwargs):
        self.make, self.kwargs, self._built = make, kwargs, None

    def __call__(self, scn, folder: Path, recorder):
        if self._built is None:
            self._built = self.make(**self.kwargs)
        return self._built(scn, folder, recorder)

    def __getstate__(self):
        return {"make": self.make, "kwargs": self.kwargs}

    def __setstate__(self, state):
        self.__init__(state["make"], **state["kwargs"])


class Serial:
    """Every run in this process, a group after another in the order of their first runs."""

    def run(self, tasks: list, execute, out: Path, rerun: str) -> Iterator[tuple[int, dict]]:
        for group in groups(tasks, 1, largest_first=False):
            own = fresh(execute) if group[0][1].share is not None else execute
            for i, planned in group:
                yield i, run_staged(planned, out, own, rerun)


def cores() -> int:
    """The cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else \
        os.cpu_count() or 1


def groups(tasks: list, workers: int, largest_first: bool = True) -> list[list]:
    """``tasks`` ((index, Planned) pairs) in groups of equal ``share`` (None: a group of its
    own), each in plan order; largest first (else in the order of their first runs) and
    halved, largest first, until there are ``workers`` groups or none can be split."""
    by: dict = {}
    for i, planned in tasks:
        key = ("run", i) if planned.share is None else ("share", planned.share)
        by.setdefault(key, []).append((i, planned))
    if not largest_first:
        return list(by.values())
    out = sorted(by.values(), key=len, reverse=True)
    while out and len(out) < workers and len(out[0]) > 1:
        big = out.pop(0)
        half = (len(big) + 1) // 2
        out = sorted(out + [big[:half], big[half:]], key=len, reverse=True)
    return out


class Schedule:
    """Hands runs to workers: a worker keeps its group until it is done, then takes the next
    waiting group."""

    def __init__(self, grouped: list[list]):
        self.waiting = deque(deque(g) for g in grouped)
        self.current: dict = {}                         # worker -> its group's runs left

    def take(self, worker) -> tuple[int, object, bool] | None:
        """(plan index, Planned, whether it starts a group with a share key: the worker then
        takes a fresh executor) for ``worker``, or None."""
        left = self.current.get(worker)
        new = not left
        if new:
            if not self.waiting:
                return None
            left = self.current[worker] = self.waiting.popleft()
        i, planned = left.popleft()
        return i, planned, new and planned.share is not None

    def pending(self, worker) -> bool:
        """Whether ``worker`` (or a replacement) has runs to take."""
        return bool(self.current.get(worker)) or bool(self.waiting)

    def hand_over(self, old, new) -> None:
        """``new`` (a replacement worker) goes on with the group ``old`` was running."""
        if old in self.current:
            self.current[new] = self.current.pop(old)


def fresh(execute):
    """A copy of a ``Made`` executor that builds its own caches; any other executor itself."""
    return pickle.loads(pickle.dumps(execute)) if isinstance(execute, Made) else execute


def pickled(execute) -> bytes:
    """The executor as bytes for the workers; ConfigurationError if it cannot be pickled."""
    try:
        return pickle.dumps(execute)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise ConfigurationError(
            "a worker backend needs a picklable executor (e.g. backends.Made(make)); got "
            f"{execute!r} ({exc}); run it with backends.Serial()") from None
