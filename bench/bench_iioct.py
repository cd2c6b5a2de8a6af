"""iiOCT acquisition benchmark: T1 at S1 (10 x 10 mm serpentine, 50 µm, about 40 000 records,
1 010 s of robot time at 2 mm/s and 40 Hz) over the model eye with SHER, kinematic and physics
modes, wall time printed beside the targets (<= 10 s kinematic, <= 60 s physics); then the
M-scan rendering of the kinematic scan's samples (``render_mscan``) with the physical signal
model off and with every effect on, beside its anchor (on <= 2 x off).

    .venv/bin/python bench/bench_iioct.py [--render-only] [--quick] [--json PATH]

--render-only (or --quick): no physics mode; --json PATH: the figures as rows
(bench/figures.py).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from figures import Figure, write_json

import sim  # noqa: F401
from sim.eye import preset
from sim.iioct import IioctSpec, render_mscan
from sim.scan import scan
from sim.scene import build_scene
from sim.trajectories import pattern

TARGETS = {"kinematic": 10.0, "physics": 60.0}
RENDER_ANCHOR = 2.0                       # every effect on costs at most 2 x the layer-only model
# every effect of sim.iioct_signal on, at the closed-sky (vitreous) values of the docs table
EVERY_EFFECT = dict(beam_waist=20e-6, waist_distance=3e-3, attenuation=16.1,
                    axial_resolution=22e-6, speckle=True, noise_model="complex")
FIGURES: list[Figure] = []            # what --json writes, collected where it is printed


def main() -> None:
    args = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    args.add_argument("--render-only", action="store_true", help="skip the physics mode")
    args.add_argument("--quick", action="store_true", help="the same as --render-only")
    args.add_argument("--json", type=Path, default=None, help="write the figures here")
    a = args.parse_args()
    modes = ["kinematic"] if a.render_only or a.quick else list(TARGETS)
    scene = build_scene(preset("model_eye"), "sher", "iioct_probe")
    p = pattern("T1", 50e-6, scene.eye.onh)
    truth = None
    for mode in modes:
        t0 = time.perf_counter()
        s = scan(scene, p, np.random.default_rng(0), mode=mode, rate=40.0)
        wall = time.perf_counter() - t0
        robot_time = float(s.motion.times[-1])
        err = np.linalg.norm(s.motion.truth.positions - s.motion.commanded, axis=1)
        print(f"T1 S1 {mode:9s}: {len(s.motion.times)} records, {robot_time:.0f} s of robot time,"
              f" wall {wall:.2f} s (target <= {TARGETS[mode]:.0f} s); tip tracking error RMS "
              f"{np.sqrt(np.mean(err ** 2)) * 1e6:.2f} µm")
        FIGURES.append(Figure("iioct", f"T1 S1 scan, {mode}: wall ({robot_time:.0f} s of robot "
                              "time)", wall, "s", target=f"<= {TARGETS[mode]:.0f} s"))
        truth = truth or s.mscan.truth
    bench_render(truth.distance, truth.cos_incidence)
    if a.json is not None:
        write_json(FIGURES, a.json)


def bench_render(distance: np.ndarray, cos_incidence: np.ndarray, repeats: int = 3) -> None:
    """Best-of-``repeats`` wall time of render_mscan, off and on interleaved (shared CPUs)."""
    off = IioctSpec()
    on = replace(off, **EVERY_EFFECT)
    render_mscan(distance[:8], cos_incidence[:8], np.random.default_rng(0), on)   # tables
    best = {"off": np.inf, "on": np.inf}
    for _ in range(repeats):
        for name, spec in (("off", off), ("on", on)):
            t0 = time.perf_counter()
            render_mscan(distance, cos_incidence, np.random.default_rng(0), spec)
            best[name] = min(best[name], time.perf_counter() - t0)
    ratio = best["on"] / best["off"]
    print(f"render_mscan T1 S1: {len(distance)} A-scans x {off.n_pixels} px, effects off "
          f"{best['off']:.2f} s, every effect on {best['on']:.2f} s = {ratio:.2f} x "
          f"(anchor <= {RENDER_ANCHOR:.0f} x)")
    FIGURES.append(Figure("iioct", "render_mscan T1 S1, effects off: wall (best)", best["off"],
                          "s"))
    FIGURES.append(Figure("iioct", "render_mscan T1 S1, every effect on: wall (best)",
                          best["on"], "s", "render_mscan, effects off", best["off"],
                          f"ratio <= {RENDER_ANCHOR:.0f}"))


if __name__ == "__main__":
    main()
