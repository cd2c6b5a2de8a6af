"""Calibration OCT benchmark (seed 001): one 512 x 1024 x 512 volume of the target board with
the needle, and of the open-sky retina with the needle tip 150 um under the ILM (Snell at the
ILM included), beside the 3 s target (seed 001's C-scan rate, 0.326 Hz); then one board
acquisition as seed 001 runs it - 9 calibration volumes, then 10 targets slightly above holes,
each reached from the base position (servo_to in physics + render) - beside the 90 s target.
A volume is 268 MB of uint8: each is dropped as soon as it is timed. Last, the shipped board
scenario end to end (``scenarios.calibration.runner``: servo, render, tip finding, LM fit,
targeting, statistics), with manual tips only (9 calibration + 1 planning + 10 target volumes,
the count of the 90 s target) and as shipped (manual and automatic passes: 30 volumes).

    .venv/bin/python bench/bench_calibration_oct.py [--repeats 3] [--png DIR] [--skip-volumes]
                                                    [--quick] [--json PATH]

--png DIR writes calib_board_bscan.png and calib_retina_bscan.png (the B-scan through the
needle tip, resampled to square pixels, the true displayed tip marked in green as in Fig. 4).
--quick: the two volumes once each (no acquisition, no scenario); --json PATH: the figures as
rows (bench/figures.py).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from figures import Figure, write_json

import sim  # noqa: F401  (headless rendering backend, before dm_control)
from sim.calibration.render import image_at, render_calibration
from sim.calibration.scene import TARGET_CENTER, build_calibration_scene, move_to
from sim.calibration.truth import tip_truth

VOLUME_TARGET_S, ACQUISITION_TARGET_S = 3.0, 90.0
N_CALIBRATION, N_TARGETS = 9, 10
ABOVE_HOLE = 50e-6          # [m] targets "slightly above the holes" (seed 001, III-D)
FIGURES: list[Figure] = []  # what --json writes, collected where it is printed


def time_volume(target: str, tip_world, repeats: int, png: Path | None) -> None:
    scene = build_calibration_scene(target)
    rng = np.random.default_rng(0)
    cscan, servo = image_at(scene, tip_world(scene), rng)
    tip = tip_truth(scene, cscan)
    if png is not None:
        _save_bscan(cscan, tip, png / f"calib_{target}_bscan.png")
    del cscan
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        cscan = render_calibration(scene, rng)
        times.append(time.perf_counter() - t0)
        del cscan
    where = (f", tip {tip.depth_below_ilm * 1e6:.1f} um under the ILM, displayed "
             f"{(tip.displayed[1] - tip.oct[1]) * 1e6:.1f} um deeper" if target == "retina"
             else "")
    print(f"volume {target} + needle 512 x 1024 x 512 uint8{where}:")
    print(f"  median {np.median(times):.2f} s (min {min(times):.2f}, {repeats} runs)   "
          f"target <= {VOLUME_TARGET_S:.1f} s;  servo to the tip {servo.time:.2f} s simulated")
    FIGURES.append(Figure("calibration", f"volume {target} + needle 512 x 1024 x 512: wall "
                          f"(median of {repeats})", float(np.median(times)), "s",
                          target=f"<= {VOLUME_TARGET_S:.0f} s"))


def time_acquisition() -> None:
    scene = build_calibration_scene("board")
    rng = np.random.default_rng(1)
    home = scene.volume_center
    servo_s = render_s = 0.0
    errors = []
    t_start = time.perf_counter()
    calibration = _calibration_points(scene)
    truth = None
    for p in calibration:
        (cscan, servo), dt = _timed(image_at, scene, p, rng)
        truth = cscan.truth if truth is None else truth             # to pick holes in view
        errors.append(servo.truth_error)
        render_s += dt
        del cscan
    for p in _targets(scene, truth, rng):
        t0 = time.perf_counter()
        move_to(scene, home, rng)                                        # base position
        servo_s += time.perf_counter() - t0
        (cscan, servo), dt = _timed(image_at, scene, p, rng)
        errors.append(servo.truth_error)
        render_s += dt
        del cscan
    total = time.perf_counter() - t_start
    print(f"board acquisition: {N_CALIBRATION} calibration + {N_TARGETS} target volumes "
          f"(servo_to + render each, back to base before each target):")
    print(f"  total {total:.1f} s   target <= {ACQUISITION_TARGET_S:.0f} s   "
          f"(image_at {render_s:.1f} s, returns to base {servo_s:.1f} s); true tip error after "
          f"servo: mean {np.mean(errors) * 1e6:.2f} um, max {np.max(errors) * 1e6:.2f} um")
    FIGURES.append(Figure("calibration", f"board acquisition, {N_CALIBRATION} + {N_TARGETS} "
                          "volumes: wall", total, "s", target=f"<= {ACQUISITION_TARGET_S:.0f} s"))


def time_scenario() -> None:
    from scenarios.calibration.runner import run_calibration
    from scenarios.schema import load
    from scenarios.shipped import CALIBRATION_FILES

    scn = load(CALIBRATION_FILES / "board.toml")
    manual = scn.model_copy(update={"tips": scn.tips.model_copy(update={"sources": ("manual",)})})
    first = None
    for label, s in (("manual tips only", manual), ("as shipped (manual + automatic)", scn)):
        t0 = time.perf_counter()
        f = run_calibration(s).figures
        total = time.perf_counter() - t0
        t = f["timings_s"]
        l2 = ", ".join(f"{k} {f[f'mean_l2_um_{k}']:.1f} um" for k in s.tips.sources)
        print(f"board scenario, {label}: {f['n_volumes']} volumes in {total:.1f} s   target "
              f"<= {ACQUISITION_TARGET_S:.0f} s for 9 + 10 volumes   (calibration "
              f"{t['calibration']:.1f} s, targeting {t['targeting']:.1f} s); mean L2 {l2}, "
              f"true {f['mean_l2_um_true']:.1f} um")
        anchor = ("board scenario, manual tips only", first) if first else (None, None)
        FIGURES.append(Figure("calibration", f"board scenario, {label}, {f['n_volumes']} "
                              "volumes: wall", total, "s", *anchor,
                              "" if first else f"<= {ACQUISITION_TARGET_S:.0f} s"))
        first = first or total


def _calibration_points(scene) -> np.ndarray:
    """(9, 3) world tip targets: full motion in U and W, depths in the lower part of the
    volume above the board (seed 001, II-D), in general position."""
    uw = np.array([0.5e-3, 1.5e-3, 2.5e-3])
    U, W = np.meshgrid(uw, uw, indexing="ij")
    v = 1.75e-3 + 0.5e-3 * ((np.arange(9) * 0.618034) % 1.0)
    p_oct = np.column_stack([U.ravel(), v, W.ravel()])
    T = scene.T_world_oct
    return p_oct @ T[:3, :3].T + T[:3, 3]


def _targets(scene, truth, rng) -> np.ndarray:
    """(10, 3) world tip targets ABOVE_HOLE above holes that lie well inside the field."""
    holes = scene.holes_world
    shown = truth.world_to_image(holes)
    inside = np.flatnonzero(np.all((shown[:, [0, 2]] > 0.2e-3) & (shown[:, [0, 2]] < 2.8e-3),
                                   axis=1))
    pick = rng.choice(inside, N_TARGETS, replace=False)
    return holes[pick] + [0.0, 0.0, ABOVE_HOLE]


def _timed(f, *args):
    t0 = time.perf_counter()
    out = f(*args)
    return out, time.perf_counter() - t0


def _save_bscan(cscan, tip, path: Path) -> None:
    from PIL import Image, ImageDraw
    u, v, w = tip.top_displayed / cscan.voxel_size
    bscan = cscan.volume[:, :, int(round(w))].T                            # (V, U)
    du, dv = cscan.voxel_size[0], cscan.voxel_size[1]
    width = int(round(bscan.shape[1] * du / dv))
    img = Image.fromarray(bscan).resize((width, bscan.shape[0]), Image.BILINEAR).convert("RGB")
    x, y = (u + 0.5) * du / dv, v
    ImageDraw.Draw(img).ellipse([x - 4, y - 4, x + 4, y + 4], outline=(0, 255, 0), width=2)
    img.save(path)
    print(f"  wrote {path} (B-scan w = {int(round(w))})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--png", type=Path, default=None)
    parser.add_argument("--skip-volumes", action="store_true")
    parser.add_argument("--quick", action="store_true",
                        help="the two volumes once each, no acquisition, no scenario")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    if args.quick:
        for target, tip in VOLUMES:
            time_volume(target, tip, 1, args.png)
    else:
        if not args.skip_volumes:
            _volumes(args)
        time_scenario()
    if args.json is not None:
        write_json(FIGURES, args.json)


VOLUMES = (("board", lambda s: s.volume_center + [0.2e-3, 0.0, 0.0]),
           ("retina", lambda s: TARGET_CENTER + [0.1e-3, 0.0, -150e-6]))


def _volumes(args) -> None:
    for target, tip in VOLUMES:
        time_volume(target, tip, args.repeats, args.png)
    time_acquisition()


if __name__ == "__main__":
    main()
