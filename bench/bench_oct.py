"""OCT C-scan benchmark: one full 512 x 128 x 1024 C-scan of the closed-sky porcine eye (Snell
at cornea and lens, retina and wires, volume fill) with every signal effect off and with every
one on (correlated speckle, roll-off, anterior loss, vessel shadows), and ray throughput on the
180 000-face retina mesh by MuJoCo (mj_multiRay, mj_ray in a Python loop) beside open3d's
RaycastingScene (Embree) and eyesim's EmbreeCaster (Embree + float64 refinement), measured in
one run.

    .venv/bin/python bench/bench_oct.py [--repeats 3] [--pivot-sweep] [--quick] [--json PATH]

--quick: one repeat; --json PATH: the figures as rows (bench/figures.py).

Anchors: one C-scan <= 1 s on this machine (2 cores); with every effect on <= 2x effects off.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import sim  # noqa: F401  (headless rendering backend, before dm_control)

# isort: split
import mujoco
import numpy as np
import open3d as o3d
from dm_control import mjcf
from figures import Figure, write_json

import octreg
from sim.eye import model_eye, porcine
from sim.eye_model import GROUP_RETINA, eye_mjcf
from sim.oct import (
    SCANNER_PIVOT_DISTANCE,
    SURFACE_THRESHOLD,
    EmbreeCaster,
    find_geom,
    paraxial_pivot,
    render_cscan,
    scanner_for_eye,
)
from sim.oct.cast import group_mask

TARGET_S = 1.0
TARGET_RATIO = 2.0
# every signal effect on, at the values proposed for the post-mortem porcine eye (the largest
# spot and the most lateral taps of the realistic presets)
ALL_ON = dict(axial_resolution=5.5e-6, lateral_resolution=30e-6, rolloff_6db_depth=2.1e-3,
              anterior_loss_db=10.0, vessel_shadow_db=10.0)
FIGURES: list[Figure] = []            # what --json writes, collected where it is printed


def time_cscan(repeats: int) -> None:
    spec = porcine()
    physics = mjcf.Physics.from_mjcf_model(eye_mjcf(spec, closed_sky=True))
    scanners = {"off": scanner_for_eye(spec, closed_sky=True),
                "on": scanner_for_eye(spec, closed_sky=True, **ALL_ON)}
    rng = np.random.default_rng(0)
    times, scans = {name: [] for name in scanners}, {}
    for _ in range(repeats + 1):                          # interleaved: the same load for both
        for name, scanner in scanners.items():
            t0 = time.perf_counter()
            cscan = render_cscan(physics, scanner, rng, anterior=spec.anterior, eye=spec)
            times[name].append(time.perf_counter() - t0)
            scans[name] = cscan
    print(f"C-scan porcine closed sky {cscan.volume.shape} uint8, refraction included:")
    for name, t in times.items():
        print(f"  effects {name:3s}: first call {t[0]:.3f} s, then median {np.median(t[1:]):.3f} s"
              f" (min {min(t[1:]):.3f})   target <= {TARGET_S:.1f} s (effects off)")
    ratio = np.median(times["on"][1:]) / np.median(times["off"][1:])
    print(f"  on / off (medians) {ratio:.2f}   target <= {TARGET_RATIO:.1f}")
    off, on = (float(np.median(times[k][1:])) for k in ("off", "on"))
    FIGURES.append(Figure("oct", "C-scan, effects off: wall (median)", off, "s",
                          target=f"<= {TARGET_S:.1f} s"))
    FIGURES.append(Figure("oct", "C-scan, every effect on: wall (median)", on, "s",
                          "C-scan, effects off", off, f"ratio <= {TARGET_RATIO:.1f}"))
    _errors(scans)
    _radii(scans["off"], physics, spec)


def _errors(scans) -> None:
    """Segmented (first pixel >= threshold) minus true surface [pixels] per setting."""
    for name, cscan in scans.items():
        pts = octreg.cscan_surface(cscan.volume, cscan.voxel_size, SURFACE_THRESHOLD)
        idx = np.rint(pts / cscan.voxel_size).astype(int)
        v = np.full(cscan.truth.dist.shape, np.nan)
        v[idx[:, 0], idx[:, 2]] = idx[:, 1]
        err = (v - cscan.truth.surface_v)[np.isfinite(cscan.truth.surface_v)]
        p1, p50, p99 = np.nanpercentile(err, [1, 50, 99])
        print(f"  segmentation error, effects {name:3s} [px]: p1 {p1:+.2f}, median {p50:+.2f}, "
              f"p99 {p99:+.2f}; |error| > 5 px {np.mean(~(np.abs(err) <= 5)) * 100:.2f} %")


def _radii(cscan, physics, spec) -> None:
    pts = octreg.to_zup(octreg.cscan_surface(cscan.volume, cscan.voxel_size,
                                             SURFACE_THRESHOLD))
    depth, mag = paraxial_pivot(spec.anterior, SCANNER_PIVOT_DISTANCE)
    print(f"  pivot {SCANNER_PIVOT_DISTANCE * 1e3:.1f} mm in front of the fovea; air-side "
          f"pivot {depth * 1e3:.2f} mm behind the cornea apex, angular magnification {mag:.3f}")
    print(f"  apparent radius porcine (closed sky) {octreg.fit_sphere(pts).radius * 1e3:.2f} mm"
          f"   seed 000: 28.8 mm")
    eye = model_eye()
    open_physics = mjcf.Physics.from_mjcf_model(eye_mjcf(eye, closed_sky=False))
    open_scan = render_cscan(open_physics, scanner_for_eye(eye, False),
                             np.random.default_rng(0))
    pts = octreg.to_zup(octreg.cscan_surface(open_scan.volume, open_scan.voxel_size,
                                             SURFACE_THRESHOLD))
    print(f"  apparent radius model eye (open sky)  {octreg.fit_sphere(pts).radius * 1e3:.2f} mm"
          f"   seed 000: 20.6 mm")


def _fan(n: int, rng) -> np.ndarray:
    """(n, 3) unit directions within 16 deg of -z."""
    d = np.column_stack([np.tan(rng.uniform(-0.28, 0.28, (n, 2))), -np.ones(n)])
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def ray_rates() -> None:
    spec = porcine()
    physics = mjcf.Physics.from_mjcf_model(eye_mjcf(spec, closed_sky=False))
    m, d = physics.model.ptr, physics.data.ptr
    origin = np.array([0.0, 0.0, SCANNER_PIVOT_DISTANCE - spec.radius])
    dirs = _fan(65536, np.random.default_rng(0))
    print(f"rays on the retina mesh ({m.mesh_facenum[m.geom_dataid[find_geom(m, 'retina')]]} "
          "faces) and wires, one shared origin:")
    rates = {"mj_multiRay": _multiray(m, d, origin, dirs),
             "mj_ray, Python loop": _mj_ray_loop(m, d, origin, dirs[:20000]),
             "open3d RaycastingScene (Embree, float32)": _open3d(m, d, origin, dirs),
             "EmbreeCaster (Embree + float64 refine + capsules)": _caster(m, d, origin, dirs)}
    for name, rate in rates.items():
        print(f"  {name:52s} {rate / 1e6:6.2f} M rays/s")
    embree = "open3d RaycastingScene (Embree, float32)"
    FIGURES.extend(Figure("oct", f"rays: {name}", rate / 1e6, "M rays/s", embree,
                          rates[embree] / 1e6) for name, rate in rates.items() if name != embree)


def _best(fn, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _multiray(m, d, origin, dirs) -> float:
    n = len(dirs)
    dist, geom = np.empty(n), np.empty(n, dtype=np.int32)
    flat = np.ascontiguousarray(dirs).ravel()
    return n / _best(lambda: mujoco.mj_multiRay(m, d, origin, flat, group_mask(GROUP_RETINA), 1,
                                                -1, geom, dist, None, n, 10.0))


def _mj_ray_loop(m, d, origin, dirs) -> float:
    gid, mask = np.zeros(1, dtype=np.int32), group_mask(GROUP_RETINA)

    def loop():
        for v in dirs:
            mujoco.mj_ray(m, d, origin, v, mask, 1, -1, gid, None)
    return len(dirs) / _best(loop, repeats=1)


def _open3d(m, d, origin, dirs) -> float:
    g = find_geom(m, "retina")
    mid = m.geom_dataid[g]
    v = m.mesh_vert[m.mesh_vertadr[mid]:m.mesh_vertadr[mid] + m.mesh_vertnum[mid]]
    f = m.mesh_face[m.mesh_faceadr[mid]:m.mesh_faceadr[mid] + m.mesh_facenum[mid]]
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor((v @ d.geom_xmat[g].reshape(3, 3).T.astype(np.float32)
                                         + d.geom_xpos[g]).astype(np.float32)),
                        o3d.core.Tensor(f.astype(np.uint32)))
    rays = o3d.core.Tensor(np.hstack([np.tile(origin, (len(dirs), 1)), dirs]).astype(np.float32))
    scene.cast_rays(rays)                                           # builds the BVH
    return len(dirs) / _best(lambda: scene.cast_rays(rays))


def _caster(m, d, origin, dirs) -> float:
    caster = EmbreeCaster(m, d)
    origins = np.tile(origin, (len(dirs), 1))
    caster.cast_group(GROUP_RETINA, origins, dirs)                 # builds the scene
    return len(dirs) / _best(lambda: caster.cast_group(GROUP_RETINA, origins, dirs))


def pivot_sweep(distances=(17.1e-3, 17.5e-3, 17.8e-3, 18.0e-3)) -> None:
    """Apparent radius of each eye's segmented C-scan per pivot distance (docs/notes.md)."""
    print("apparent radius [mm] per pivot distance   seed 000: model eye 20.6, porcine 28.8")
    eyes = ((model_eye(), False), (porcine(), True))
    physics = [mjcf.Physics.from_mjcf_model(eye_mjcf(e, closed_sky=c)) for e, c in eyes]
    for L in distances:
        radii = []
        for (eye, closed), ph in zip(eyes, physics):
            scan = render_cscan(ph, scanner_for_eye(eye, closed, pivot_distance=L),
                                np.random.default_rng(0), anterior=eye.anterior if closed else None)
            pts = octreg.to_zup(octreg.cscan_surface(scan.volume, scan.voxel_size,
                                                     SURFACE_THRESHOLD))
            radii.append(octreg.fit_sphere(pts).radius * 1e3)
        print(f"  L = {L * 1e3:.1f} mm: model eye (open sky) {radii[0]:.2f}, porcine (closed "
              f"sky) {radii[1]:.2f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pivot-sweep", action="store_true",
                        help="also print the apparent radii over pivot distances")
    parser.add_argument("--quick", action="store_true", help="one repeat")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    time_cscan(1 if args.quick else args.repeats)
    ray_rates()
    if args.pivot_sweep:
        pivot_sweep()
    if args.json is not None:
        write_json(FIGURES, args.json)


if __name__ == "__main__":
    main()
