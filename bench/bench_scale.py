"""Sweep scaling benchmark: the default sweep (seed 000's Table 1) x 2 seeds, 48 runs in the
ideal world, with 1 and with 2 workers, on the process pool and on Ray, all in one
invocation: wall time per configuration, the speed-up (1 worker / 2 workers) per backend
beside the 1.7x target, and runs/s after 12, 24 and 48 finished runs (cumulative, and over
each stretch: the cost per run stays flat as the sweep grows). Then the default sweep (24 runs)
with 2 workers on the pool in the ideal world beside the 50 s target, and in the realistic
world (when pool is among --backends).

    .venv/bin/python bench/bench_scale.py [--out runs/bench_scale] [--backends pool,ray]
                                          [--seeds 2] [--skip-default] [--quick] [--json PATH]

1 worker is one worker process (pool) or one actor (Ray), as 2 workers are two, so both pay the
same start-up (the CLI's --workers 1 runs in its own process instead). Before each backend's
timed runs, one untimed run starts what they share (the pool's forkserver with its preloaded
modules; Ray, started once here with 2 CPUs, its start-up printed beside and not in the walls).
Finish times come from the sweep's progress callback. Each configuration writes
OUT/<backend>_<n>w (earlier runs there are replaced); the machine is shared, so each line gives
the load average at its start. --quick: the plan of bench_sweep.py --quick (2 runs per seed)
to try the code path; no target applies and the realistic world is left out. --json PATH: the
figures as rows (bench/figures.py).

Anchors: speed-up >= 1.7x on 2 cores for both backends; default sweep with 2 workers in the
ideal world <= 50 s on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

from bench_sweep import plan, planned_rows
from figures import Figure, machine, write_json

import sim  # noqa: F401
from scenarios.errors import ConfigurationError
from scenarios.pool import Pool
from scenarios.raycluster import Ray, require_ray
from scenarios.registration.sweep import sweep

SPEEDUP_TARGET = 1.7            # 1 worker / 2 workers, 2 cores, each backend
DEFAULT_TARGET_S = 50.0         # [s] wall, default sweep, 2 workers, ideal world, 2 cores
WORKERS = (1, 2)
BACKENDS = ("pool", "ray")


@dataclass(frozen=True)
class Timing:
    """One sweep: wall [s], each run's finish [s from the start], runs, failed runs, and the
    1-minute load average at its start."""

    wall: float
    finished: tuple[float, ...]
    runs: int
    failed: int
    load: float


def engine(backend: str, workers: int):
    return Pool(workers) if backend == "pool" else Ray(workers)


def timed(runs: list, out: Path, backend) -> Timing:
    """Run ``runs`` into ``out`` on ``backend``, replacing earlier runs there."""
    load, finished = os.getloadavg()[0], []
    t0 = time.perf_counter()

    def progress(done: int, name: str) -> None:
        if name:                                  # "" once before the work
            finished.append(time.perf_counter() - t0)

    rows = sweep(runs, out, progress=progress, overwrite=True, backend=backend)
    wall = time.perf_counter() - t0
    failed = sum(str(r.get("status", "")).startswith("failed")
                 for r in planned_rows(rows, runs))
    return Timing(wall, tuple(finished), len(runs), failed, load)


def checkpoints(n: int) -> list[int]:
    """After how many finished runs the rate is read: a quarter, half and all (12, 24, 48)."""
    return sorted({max(1, round(n * f)) for f in (0.25, 0.5, 1.0)})


def rates(t: Timing) -> tuple[list[float], list[float]]:
    """(runs/s after each checkpoint, runs/s over each stretch between checkpoints)."""
    marks = [k for k in checkpoints(t.runs) if k <= len(t.finished)]
    cumulative = [k / t.finished[k - 1] for k in marks]
    stretch, prev_k, prev_t = [], 0, 0.0
    for k in marks:
        stretch.append((k - prev_k) / max(t.finished[k - 1] - prev_t, 1e-9))
        prev_k, prev_t = k, t.finished[k - 1]
    return cumulative, stretch


def start_ray(cpus: int) -> float:
    """Start a local Ray as scenarios.raycluster does; its start-up [s]."""
    import ray

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    t0 = time.perf_counter()
    ray.init(num_cpus=cpus, include_dashboard=False, logging_level="warning")
    return time.perf_counter() - t0


def scale(backends: list[str], out: Path, seeds: int, quick: bool) -> list[Figure]:
    """The 48-run sweep at 1 and 2 workers per backend; print and return its figures."""
    runs = plan("ideal", quick, seeds)
    what = "quick plan" if quick else "default sweep"
    print(f"{len(runs)} runs ({what} x {seeds} seeds, ideal world), 1 and {WORKERS[-1]} workers")
    marks = checkpoints(len(runs))
    spans = " / ".join(f"{a + 1}-{b}" for a, b in zip([0] + marks, marks))
    print(f"{'backend':8s} {'workers':>7s} {'wall s':>8s}  runs/s after "
          f"{' / '.join(map(str, marks))} runs (runs {spans})  failed  load")
    figs = []
    for backend in backends:
        started = None
        if backend == "ray":
            try:
                require_ray()
            except ConfigurationError as exc:
                print(f"ray      not run: {exc}")
                figs.append(Figure("scale", "ray: not run", None, "", target=str(exc)))
                continue
            started = start_ray(max(WORKERS))
        try:
            timed(plan("ideal", True, None)[:1], out / f"{backend}_warmup", engine(backend, 1))
            walls = {}
            for w in WORKERS:
                t = timed(runs, out / f"{backend}_{w}w", engine(backend, w))
                walls[w] = t.wall
                figs += _line(backend, w, t, what, walls[WORKERS[0]])
        finally:
            if started is not None:
                import ray
                ray.shutdown()
        speedup = walls[WORKERS[0]] / walls[WORKERS[-1]]
        target = "" if quick else f">= {SPEEDUP_TARGET:.1f}x"
        print(f"{backend} speed-up, {WORKERS[0]} / {WORKERS[-1]} workers: {speedup:.2f}x"
              + (f" (target {target})" if target else "")
              + ("" if started is None else f"; Ray start-up {started:.1f} s, not in the walls"))
        figs.append(Figure("scale", f"{backend}, {len(runs)} runs: speed-up {WORKERS[0]} / "
                           f"{WORKERS[-1]} workers", speedup, "x", target=target))
        if started is not None:
            figs.append(Figure("scale", "Ray start-up (local, 2 CPUs)", started, "s"))
    return figs


def _line(backend: str, workers: int, t: Timing, what: str, base: float) -> list[Figure]:
    """Print one configuration's line; its figures (wall beside ``base``, the 1-worker wall;
    runs/s after each checkpoint beside the first)."""
    cumulative, stretch = rates(t)
    print(f"{backend:8s} {workers:7d} {t.wall:8.1f}  "
          f"{' / '.join(f'{r:.3f}' for r in cumulative)} "
          f"({' / '.join(f'{r:.3f}' for r in stretch)}) {t.failed:7d} {t.load:5.2f}")
    label = f"{backend}, {t.runs} runs ({what}), {workers} worker{'s' * (workers > 1)}"
    anchor = (None, None) if workers == WORKERS[0] else (f"{backend}, {WORKERS[0]} worker", base)
    figs = [Figure("scale", f"{label}: wall", t.wall, "s", *anchor)]
    marks = [k for k in checkpoints(t.runs) if k <= len(t.finished)]
    for k, r in zip(marks, cumulative):
        first = k == marks[0]
        figs.append(Figure("scale", f"{label}: runs/s after {k} runs", r, "runs/s",
                           None if first else f"runs/s after {marks[0]} runs",
                           None if first else cumulative[0], "" if first else "flat: ratio ~1"))
    return figs


def default_sweep(out: Path, quick: bool) -> list[Figure]:
    """The default sweep (24 runs) with 2 workers on the pool, ideal then realistic."""
    figs, walls = [], {}
    for world in ("ideal",) if quick else ("ideal", "realistic"):
        runs = plan(world, quick, None)
        t = timed(runs, out / f"default_{world}_pool_2w", engine("pool", WORKERS[-1]))
        walls[world] = t.wall
        what = "quick plan" if quick else "default sweep"
        target = "" if quick or world != "ideal" else f"<= {DEFAULT_TARGET_S:.0f} s"
        print(f"{what} ({len(runs)} runs), pool, {WORKERS[-1]} workers, {world} world: "
              f"{t.wall:.1f} s wall" + (f" (target {target}, 2 cores)" if target else "")
              + f"; {t.failed} failed; load {t.load:.2f}")
        anchor = ("ideal world", walls["ideal"]) if world != "ideal" else (None, None)
        figs.append(Figure("scale", f"{what}, {len(runs)} runs, pool, {WORKERS[-1]} workers, "
                           f"{world} world: wall", t.wall, "s", *anchor, target))
    if quick:
        print("realistic world: not run with --quick")
    return figs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_scale"))
    parser.add_argument("--backends", default="pool,ray",
                        help="comma-separated, of pool and ray, timed in this order")
    parser.add_argument("--seeds", type=int, default=2, help="seeds 0 .. N-1 per configuration")
    parser.add_argument("--skip-default", action="store_true",
                        help="without the 24-run default sweep lines (run with pool only)")
    parser.add_argument("--quick", action="store_true", help="a plan of two cheap runs per seed")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if not backends or set(backends) - set(BACKENDS) or args.seeds < 1:
        parser.error(f"--backends: expected a comma-separated list of {', '.join(BACKENDS)}; "
                     "--seeds: expected >= 1")
    print(machine())
    figs = scale(backends, args.out, args.seeds, args.quick)
    if "pool" in backends and not args.skip_default:
        figs += default_sweep(args.out, args.quick)
    if args.json is not None:
        write_json(figs, args.json)


if __name__ == "__main__":
    main()
