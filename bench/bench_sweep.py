"""The default sweep (seed 000's Table 1: 24 runs) end to end on one worker, in the realistic
world (the default: every effect on, the path in physics) beside the ideal world (the first
release's sensors, kinematic), both measured in the same invocation, with the per-stage
breakdown summed over the runs. Target: the realistic sweep in at most 90 s.

    .venv/bin/python bench/bench_sweep.py [--out runs/bench_sweep] [--worlds realistic,ideal]
                                          [--quick] [--json PATH]

Each world's runs go to OUT/<world> (its earlier runs there are replaced). --quick: a plan of
two runs (model eye, T2 S3, CC off and on, the path acquired, judged against its own cloud, a
128 x 32 OCT grid) to try the code path, the target not applied; --json PATH: the figures as
rows (bench/figures.py).
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

from figures import Figure, write_json

import sim  # noqa: F401
from scenarios.registration.sweep import SweepFilter, plan_runs, sweep

TARGET_S = 90.0                 # [s] wall, realistic world, one worker (issue: realistic world)
STAGES = ("t_simulation_s", "t_sphere_fit_s", "t_curvature_correction_s",
          "t_initial_alignment_s", "t_icp_s", "t_metrics_s", "t_evaluation_s")
# the smoke-test plan of --quick (here and in bench_scale.py): two cheap runs of one acquisition
QUICK_FILTER = SweepFilter(trajectories=("T2",), spacings=("S3",), eyes=("model_eye",))
QUICK_SETS = ('trajectory.source="acquired"', 'evaluation.reference="trajectory"',
              "oct.grid=[128, 32]")


def plan(world: str, quick: bool = False, seeds: int | None = None) -> list:
    """The default sweep in ``world`` (``seeds``: once per seed 0 .. seeds-1; None: the files'
    seeds); ``quick``: the QUICK plan."""
    sets = [f'world="{world}"', *(QUICK_SETS if quick else ())]
    return plan_runs(QUICK_FILTER if quick else SweepFilter(), sets=sets,
                     seeds=None if seeds is None else list(range(seeds)))


def planned_rows(rows: list[dict], runs: list) -> list[dict]:
    """The rows of ``runs`` among a sweep's (its table holds every run folder present)."""
    names = {r.name for r in runs}
    return [r for r in rows if r["run"] in names]


def timed(world: str, out: Path, quick: bool = False) -> tuple[float, dict, int]:
    """(wall [s], per-stage totals [s], runs) of the default sweep in ``world`` (``quick``:
    the QUICK plan)."""
    runs = plan(world, quick)
    t0 = time.perf_counter()
    rows = sweep(runs, out / world, overwrite=True)
    wall = time.perf_counter() - t0
    rows = planned_rows(rows, runs)
    totals = defaultdict(float)
    for r in rows:
        for k in STAGES:
            totals[k] += float(r.get(k) or 0.0)
    return wall, totals, len(rows)


def main(out: Path, worlds: list[str], quick: bool = False) -> list[Figure]:
    """Print the table; return its figures (walls and stage totals, realistic beside ideal)."""
    results = {w: timed(w, out, quick) for w in worlds}
    print(f"{'stage':24s}" + "".join(f"{w:>12s}" for w in worlds))
    for k in STAGES:
        print(f"  {k[2:-2]:22s}" + "".join(f"{results[w][1][k]:11.1f}s" for w in worlds))
    other = [results[w][0] - sum(results[w][1].values()) for w in worlds]
    print(f"  {'other (I/O, report)':22s}" + "".join(f"{o:11.1f}s" for o in other))
    print(f"{'wall':24s}" + "".join(f"{results[w][0]:11.1f}s" for w in worlds))
    for w in worlds:
        wall, _, n = results[w]
        target = f" (target <= {TARGET_S:.0f} s)" if w == "realistic" and not quick else ""
        plan = "quick plan" if quick else "default sweep"
        print(f"{w} {plan}: {n} runs in {wall:.1f} s wall, one worker{target}")
    if {"realistic", "ideal"} <= set(worlds):
        print(f"realistic / ideal: {results['realistic'][0] / results['ideal'][0]:.2f}x")
    print("simulation = scenes, OCT volumes and iiOCT scans, each made once per world and shared")
    return figures(results, quick)


def figures(results: dict, quick: bool) -> list[Figure]:
    """Each world's wall and stage totals; the realistic world's beside the ideal's (whose
    stages are then anchors only)."""
    out = []
    both = {"realistic", "ideal"} <= set(results)
    for w, (wall, totals, n) in results.items():
        anchor = w == "realistic" and both
        plan = f"{'quick plan' if quick else 'default sweep'}, {n} runs, one worker"
        target = f"<= {TARGET_S:.0f} s" if w == "realistic" and not quick else ""
        out.append(Figure("sweep", f"{w} {plan}: wall", wall, "s",
                          f"ideal {plan}" if anchor else None,
                          results["ideal"][0] if anchor else None, target))
        if anchor or not both:                  # the ideal world's stages: as anchors
            out.extend(Figure("sweep", f"{w} {plan}: {k[2:-2]} (sum)", totals[k], "s",
                              f"ideal: {k[2:-2]}" if anchor else None,
                              results["ideal"][1][k] if anchor else None) for k in STAGES)
    return out


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_sweep"))
    parser.add_argument("--worlds", default="realistic,ideal",
                        help="comma-separated worlds, timed in this order")
    parser.add_argument("--quick", action="store_true", help="a plan of two cheap runs")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    rows = main(args.out, [w.strip() for w in args.worlds.split(",") if w.strip()], args.quick)
    if args.json is not None:
        write_json(rows, args.json)
