"""iiOCT acquisition benchmark: T1 at S1 (10 x 10 mm serpentine, 50 µm, about 40 000 records,
1 010 s of robot time at 2 mm/s and 40 Hz) over the model eye with SHER, kinematic and physics
modes, wall time printed beside the targets (<= 10 s kinematic, <= 60 s physics).

    .venv/bin/python bench/bench_iioct.py
"""

from __future__ import annotations

import time

import numpy as np

import sim  # noqa: F401
from sim.eye import preset
from sim.scan import scan
from sim.scene import build_scene
from sim.trajectories import pattern

TARGETS = {"kinematic": 10.0, "physics": 60.0}


def main() -> None:
    scene = build_scene(preset("model_eye"), "sher", "iioct_probe")
    p = pattern("T1", 50e-6, scene.eye.onh)
    for mode, target in TARGETS.items():
        t0 = time.perf_counter()
        s = scan(scene, p, np.random.default_rng(0), mode=mode, rate=40.0)
        wall = time.perf_counter() - t0
        robot_time = float(s.motion.times[-1])
        err = np.linalg.norm(s.motion.truth.positions - s.motion.commanded, axis=1)
        print(f"T1 S1 {mode:9s}: {len(s.motion.times)} records, {robot_time:.0f} s of robot time,"
              f" wall {wall:.2f} s (target <= {target:.0f} s); tip tracking error RMS "
              f"{np.sqrt(np.mean(err ** 2)) * 1e6:.2f} µm")


if __name__ == "__main__":
    main()
