"""The default sweep (seed 000's Table 1: 24 runs) end to end, wall time beside the 60 s target,
with the per-stage breakdown summed over the runs.

    .venv/bin/python bench/bench_sweep.py [--out runs/bench_sweep]
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import sim  # noqa: F401
from scenarios.registration.sweep import SweepFilter, plan_runs, sweep

STAGES = ("t_simulation_s", "t_sphere_fit_s", "t_curvature_correction_s",
          "t_initial_alignment_s", "t_icp_s", "t_metrics_s", "t_evaluation_s")


def main(out: Path) -> None:
    runs = plan_runs(SweepFilter())
    t0 = time.perf_counter()
    rows = sweep(runs, out)
    wall = time.perf_counter() - t0
    totals = defaultdict(float)
    for r in rows:
        for k in STAGES:
            totals[k] += float(r.get(k) or 0.0)
    print(f"default sweep: {len(rows)} runs in {wall:.1f} s wall (target <= 60 s)")
    for k in STAGES:
        print(f"  {k[2:-2]:22s} {totals[k]:7.1f} s")
    print(f"  {'other (I/O, report)':22s} {wall - sum(totals.values()):7.1f} s")
    print("  simulation = scenes, OCT volumes and iiOCT scans, each made once and shared")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/bench_sweep"))
    main(parser.parse_args().out)
