"""ICP benchmark: a T1 S1-sized pair (65 536 OCT points, 40 000 iiOCT points with 10 µm noise,
starting 200 µm and 2° off), eyesim's coarse-to-fine ICP beside open3d's ``registration_icp``
with seed 000's parameters (20 µm, 100 iterations, relative RMSE 1e-6), measured in one run.

    .venv/bin/python bench/bench_icp.py [--seeds 5] [--quick] [--json PATH]

--quick: one seed; --json PATH: the figures as rows (bench/figures.py).

Anchors: target <= 0.3 s here; seed 000 reports 5.29 s on an i5 laptop.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).parent))
from figures import Figure, write_json  # noqa: E402
from icp_pair import make_icp_pair  # noqa: E402

from octreg import RegistrationFailedError, estimate_normals, icp_point_to_plane  # noqa: E402

reg = o3d.pipelines.registration


def open3d_paper(src, tgt, T_init):
    """open3d point-to-plane ICP with seed 000's parameters, target normals included."""
    pcd_s = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pcd_t = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
    pcd_t.normals = o3d.utility.Vector3dVector(estimate_normals(tgt))
    return reg.registration_icp(pcd_s, pcd_t, 20e-6, T_init,
                                reg.TransformationEstimationPointToPlane(),
                                reg.ICPConvergenceCriteria(1e-6, 1e-6, 100)).transformation


METHODS = {
    "eyesim (coarse-to-fine, 10k subsample)": lambda s, t, T0: icp_point_to_plane(
        s, t, T0, coarse_distance=640e-6).T,
    "eyesim, paper single stage, full source": lambda s, t, T0: icp_point_to_plane(
        s, t, T0, coarse_distance=None, max_source_points=None).T,
    "open3d registration_icp, paper parameters": open3d_paper,
}


def errors(T, T_true, fid_src, fid_tgt):
    """(fiducial RMS [µm], rotation error [deg])."""
    e = np.linalg.norm(fid_src @ T[:3, :3].T + T[:3, 3] - fid_tgt, axis=1)
    rot = Rotation.from_matrix(T[:3, :3] @ T_true[:3, :3].T).magnitude()
    return float(np.sqrt(np.mean(e ** 2)) * 1e6), float(np.rad2deg(rot))


OURS = "eyesim (coarse-to-fine, 10k subsample)"
ANCHOR = "open3d registration_icp, paper parameters"
FLOOR = "open3d from the true pose (noise floor)"


def run(seeds: int) -> list[Figure]:
    """Print the table; return its figures (wall and fiducial RMS medians, beside open3d)."""
    rows = {name: [] for name in METHODS} | {FLOOR: []}
    for seed in range(seeds):
        src, tgt, T_true, fs, ft = make_icp_pair(np.random.default_rng(seed))
        for name, fn in METHODS.items():
            t0 = time.perf_counter()
            try:
                T = fn(src, tgt, np.eye(4))
            except RegistrationFailedError:
                T = np.eye(4)
            rows[name].append((time.perf_counter() - t0, *errors(T, T_true, fs, ft)))
        t0 = time.perf_counter()
        T = open3d_paper(src, tgt, T_true)
        rows[FLOOR].append(
            (time.perf_counter() - t0, *errors(T, T_true, fs, ft)))
    print(f"ICP on {len(src)} OCT x {len(tgt)} iiOCT points, 10 µm noise, start 200 µm / 2° off, "
          f"{seeds} seeds (median [max])")
    print(f"{'method':46s} {'wall s':>14s} {'fiducial RMS µm':>18s} {'rotation deg':>16s}")
    for name, vals in rows.items():
        v = np.array(vals)
        cells = [f"{np.median(v[:, i]):.3f} [{v[:, i].max():.3f}]" for i in range(3)]
        print(f"{name:46s} {cells[0]:>14s} {cells[1]:>18s} {cells[2]:>16s}")
    print("anchors: target <= 0.3 s on this machine; seed 000: 5.29 s (i5-1245U)")
    med = {name: np.median(np.array(vals), axis=0) for name, vals in rows.items()}
    figs = [Figure("icp", f"{name}: wall (median of {seeds})", med[name][0], "s", ANCHOR,
                   med[ANCHOR][0], "<= 0.3 s" if name == OURS else "")
            for name in METHODS if name != ANCHOR]
    return figs + [Figure("icp", f"{name}: fiducial RMS (median)", med[name][1], "µm", FLOOR,
                          med[FLOOR][1]) for name in METHODS]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="one seed")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()
    figures = run(1 if args.quick else args.seeds)
    if args.json is not None:
        write_json(figures, args.json)
