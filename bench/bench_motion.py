"""Benchmark: an iiOCT acquisition of the T1 S1 path of seed 000 (10 x 10 mm serpentine grid,
50 µm line spacing, 2 mm/s, 50 Hz: ~1010 s of robot time, ~50 000 samples) by each robot with
the iiOCT probe, in kinematic and physics mode. Prints wall times beside the targets
(kinematic <= 10 s, physics <= 60 s) and the tracking error against the commanded path.

Run: ``.venv/bin/python bench/bench_motion.py`` (add ``--quick`` for a 1 mm spacing run,
``--json PATH`` to write the figures as rows, bench/figures.py).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from figures import Figure, write_json

from sim import motion
from sim.robots import make_rig, rcm4dof

TARGETS = {"kinematic": 10.0, "physics": 60.0}      # [s] wall time
SIDE, SPACING = 10e-3, 50e-6                         # [m], T1 S1 of seed 000


def serpentine(side: float, spacing: float, center) -> np.ndarray:
    """Corners (N, 3) [m] of a square serpentine grid in the plane z = center[2]."""
    ys = np.arange(0.0, side + 1e-12, spacing) - side / 2
    xs = np.array([-side / 2, side / 2])
    rows = [np.column_stack([xs if i % 2 == 0 else xs[::-1], [y, y], [0.0, 0.0]])
            for i, y in enumerate(ys)]
    return np.vstack(rows) + np.asarray(center, dtype=float)


def rigs():
    """(label, rig, grid centre) for SHER open-sky and the RCM robot closed-sky."""
    sher = make_rig("sher", "iioct_probe")
    # off the 1 µm encoder lattice, or SHER's quantisation would never show
    sher_tip = sher.kin.tip(np.array(sher.spec.home))[0] + [3.3e-7, -2.1e-7, 1.3e-7]
    T_world_base = rcm4dof.base_pose([0.0, 0.0, 0.02], [0.0, 0.0, -1.0])   # RCM 20 mm above
    rcm = make_rig("rcm4dof", "iioct_probe", T_world_base)
    return [("sher + iioct_probe", sher, sher_tip), ("rcm4dof + iioct_probe", rcm, np.zeros(3))]


def run(spacing: float) -> list[Figure]:
    """Print the table; return its wall times (the targets hold at seed 000's spacing)."""
    figures = []
    print(f"T1 grid {SIDE * 1e3:.0f} x {SIDE * 1e3:.0f} mm, spacing {spacing * 1e6:.0f} µm, "
          f"{motion.DEFAULT_SPEED * 1e3:.0f} mm/s, {motion.DEFAULT_RATE:.0f} Hz")
    for label, rig, center in rigs():
        waypoints = serpentine(SIDE, spacing, center)
        for mode, target in TARGETS.items():
            start = time.perf_counter()
            driven = motion.drive(rig, waypoints, np.random.default_rng(0), mode=mode)
            wall = time.perf_counter() - start
            truth = np.linalg.norm(driven.truth.positions - driven.commanded, axis=1)
            meas = np.linalg.norm(driven.positions - driven.commanded, axis=1)
            print(f"  {label:22s} {mode:9s} {len(driven.times):6d} samples "
                  f"{driven.times[-1]:7.1f} s robot time   wall {wall:6.2f} s (target <= "
                  f"{target:.0f} s)   tip error RMS/max: truth {_rms(truth):.2f}/"
                  f"{truth.max() * 1e6:.2f} µm, measured {_rms(meas):.2f} µm")
            figures.append(Figure("motion", f"{label}, {mode}, {spacing * 1e6:.0f} µm "
                                  f"spacing: wall", wall, "s", target=f"<= {target:.0f} s"
                                  if spacing == SPACING else ""))
    return figures


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e ** 2)) * 1e6)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 mm spacing")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    figures = run(1e-3 if args.quick else SPACING)
    if args.json is not None:
        write_json(figures, args.json)
