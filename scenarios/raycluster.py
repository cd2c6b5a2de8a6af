"""Ray for the batch engine (``backends``; the optional extra ``eyesim[ray]``): one actor per
worker, runs handed out by ``backends.Schedule`` (a group stays on its actor, whose executor
and caches live in the actor's process), rows returned as runs finish.

Without an address a local Ray with ``workers`` CPUs is started (and shut down after); with
one, the existing cluster is joined (``workers`` default: its CPUs). Actors write their runs'
folders themselves, so ``--out`` must be on a filesystem every node mounts at the same path (a
run whose folder the driver cannot see stops the batch with a clear error). An actor that dies
is restarted and its run retried (``retries`` times); a run whose retries are spent is recorded
as lost (``--resume`` runs it again). Ray kills a job's actors when its driver dies.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Iterator
from importlib.util import find_spec
from pathlib import Path

from .backends import Schedule, WorkerError, cores, groups, pickled
from .errors import ConfigurationError
from .runfolder import run_staged, write_failed
from .threads import limit_threads


def require_ray() -> None:
    """ConfigurationError unless the ray package can be imported."""
    if find_spec("ray") is None:
        raise ConfigurationError("--backend ray: expected the ray package, got none; install "
                                 "it with pip install 'eyesim[ray]'")


class Ray:
    """``workers`` actors (None: every CPU) on a local Ray, or on the cluster at
    ``address``; an actor that dies is restarted and its run retried ``retries`` times."""

    def __init__(self, workers: int | None = None, address: str | None = None,
                 retries: int = 2):
        self.workers, self.address, self.retries = workers, address, retries

    def run(self, tasks: list, execute, out: Path, rerun: str) -> Iterator[tuple[int, dict]]:
        import ray

        blob = pickled(execute)
        started = self._connect(ray)
        actors = []
        try:
            n = self.workers or int(ray.cluster_resources().get("CPU", 1))
            schedule = Schedule(groups(tasks, n))
            worker = ray.remote(_Worker).options(num_cpus=1, max_restarts=-1,
                                                 max_task_retries=self.retries)
            actors = [worker.remote(blob, str(out), rerun) for _ in range(min(n, len(tasks)))]
            inflight = {}
            for actor in actors:
                _give(actor, schedule, inflight)
            while inflight:
                (ref,), _ = ray.wait(list(inflight), num_returns=1)
                actor, i, planned = inflight.pop(ref)
                yield i, _row(ray, ref, Path(out), planned, self.retries)
                _give(actor, schedule, inflight)
        finally:
            for actor in actors:
                ray.kill(actor)
            if started:
                ray.shutdown()

    def _connect(self, ray) -> bool:
        """Join the cluster at ``address``, an initialised Ray, or start a local one (True)."""
        if ray.is_initialized():
            return False
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")     # no network at run time
        if self.address is not None:
            try:
                ray.init(address=self.address, logging_level="warning")
            except (ConnectionError, ValueError, RuntimeError) as exc:
                raise ConfigurationError(f"--address {self.address}: expected a running Ray "
                                         f"cluster, got {exc}") from None
            return True
        ray.init(num_cpus=self.workers or cores(), include_dashboard=False,
                 logging_level="warning")
        return True


class _Worker:
    """A Ray actor: runs into ``out``, a fresh executor per group of a share (kept between
    its runs)."""

    def __init__(self, blob: bytes, out: str, rerun: str):
        self.blob, self.out, self.rerun, self.execute = blob, Path(out), rerun, None
        limit_threads(1)                        # its one CPU (num_cpus=1), as Ray's OMP default

    def run(self, planned, fresh: bool) -> dict:
        if fresh or self.execute is None:            # a restarted actor builds its own
            self.execute = pickle.loads(self.blob)
        return run_staged(planned, self.out, self.execute, self.rerun)


def _give(actor, schedule: Schedule, inflight: dict) -> None:
    nxt = schedule.take(actor)
    if nxt is not None:
        i, planned, fresh = nxt
        inflight[actor.run.remote(planned, fresh)] = (actor, i, planned)


def _row(ray, ref, out: Path, planned, retries: int) -> dict:
    """The run's row; a lost record when its actor died on every try; WorkerError on a bug."""
    try:
        row = ray.get(ref)
    except ray.exceptions.RayActorError as exc:
        return write_failed(out / planned.name, planned,
                            f"worker died on {retries + 1} tries ({type(exc).__name__})",
                            lost=True)
    except ray.exceptions.RayTaskError as exc:
        raise WorkerError(f"run {planned.name} raised in a Ray worker:\n{exc}") from None
    if not (out / planned.name / "result.json").exists():
        raise ConfigurationError(f"--backend ray: run {planned.name} finished on a worker, but "
                                 f"{out / planned.name / 'result.json'} is not on this machine; "
                                 "expected --out on a filesystem every Ray node mounts at the "
                                 "same path")
    return row
