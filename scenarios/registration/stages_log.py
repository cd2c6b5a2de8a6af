"""The OCT and the registration for the recording (``scenarios.record``): the C-scan's B-scans
on a ``bscan`` index timeline with the segmented surface over each, and the OCT cloud raw ->
corrected -> aligned -> (ICP's poses) -> registered on a ``step`` timeline (raw and corrected
in the OCT's own frame, then in the iiOCT's, coloured by the distance to its cloud), with the
landmarks and fiducials labelled."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from octreg import nearest_distances

STAGES = ("raw", "corrected", "aligned", "registered")
BSCAN_ROWS = 384                 # [px] the largest depth of a logged B-scan
ICP_STEPS, ICP_POINTS = 12, 20_000       # ICP poses shown between aligned and registered


def record_bscans(rec, oct_cloud, every: int = 1) -> None:
    """Every ``every``-th B-scan (slow axis W) of the C-scan volume (U, V, W), depth down, and
    the segmented surface pixels on it."""
    volume, pixels = oct_cloud.cscan.volume, oct_cloud.pixels
    step = max(1, int(np.ceil(volume.shape[1] / BSCAN_ROWS)))
    for w in range(0, volume.shape[2], every):
        rec.indexed("/oct/bscans", "bscan", w, "image", image=volume[:, ::step, w].T)
        on = pixels[pixels[:, 2] == w]
        rec.indexed("/oct/bscans/surface", "bscan", w, "points2d",
                    points=np.column_stack([on[:, 0] + 0.5, on[:, 1] / step + 0.5]),
                    color=(255, 60, 60))


def record_stages(rec, res, target_points: np.ndarray, target_landmarks) -> None:
    """The pipeline's clouds step by step (``PipelineResult``), the aligned and registered ones
    (in the iiOCT frame) coloured by distance to the iiOCT cloud on one scale, with the fovea
    and ONH where each step puts them."""
    d = [None, None] + [nearest_distances(getattr(res, s), target_points) for s in STAGES[2:]]
    vmax = max(float(np.percentile(d[-1], 95)), 1e-12)
    rec.points("/registration/iioct", target_points, color=(80, 200, 255), radius=10e-6)
    rec.indexed("/registration/iioct_landmarks", "step", 0, "points3d",
                points=target_landmarks.as_array(), labels=["fovea", "ONH"],
                color=(80, 200, 255), radius=80e-6)
    steps, at = _steps(res), _landmark_rows(res)
    for stage, dist in zip(STAGES, d):
        k = steps.index(stage) if stage != "registered" else len(steps) - 1
        rec.indexed("/registration/oct", "step", k, "points3d", points=getattr(res, stage),
                    values=dist, vmax=vmax, color=(255, 180, 60))
        rec.indexed("/registration/oct_landmarks", "step", k, "points3d",
                    points=getattr(res, stage)[at], labels=[f"fovea ({stage})", "ONH"],
                    color=(255, 180, 60), radius=80e-6)
    _icp_steps(rec, res, target_points, steps, vmax)
    if res.fiducials_registered is not None:
        labels = [f"F{i + 1}" for i in range(len(res.fiducials_registered))]
        rec.indexed("/registration/fiducials", "step", len(steps) - 1, "points3d",
                    points=res.fiducials_registered, labels=labels, color=(60, 255, 120),
                    radius=60e-6)


def _steps(res) -> list:
    """The step timeline: the stages, with up to ICP_STEPS ICP poses (indices into its path)
    between aligned and registered."""
    path = None if res.icp is None else res.icp.path
    if path is None or len(path) < 3:
        return list(STAGES)
    inner = np.unique(np.linspace(1, len(path) - 2, min(ICP_STEPS, len(path) - 2)).astype(int))
    return [*STAGES[:3], *(int(i) for i in inner), STAGES[3]]


def _icp_steps(rec, res, target_points: np.ndarray, steps: list, vmax: float) -> None:
    """The corrected cloud (at most ICP_POINTS of it) at the ICP poses of ``steps``."""
    cloud = res.corrected[::max(1, len(res.corrected) // ICP_POINTS)]
    for k, i in enumerate(steps):
        if isinstance(i, int):
            T = res.icp.path[i]
            moved = cloud @ T[:3, :3].T + T[:3, 3]
            rec.indexed("/registration/oct", "step", k, "points3d", points=moved,
                        values=nearest_distances(moved, target_points), vmax=vmax)


def _landmark_rows(res) -> np.ndarray:
    """(2,) rows of the fovea and the ONH in the clouds: the landmarks are (snapped to, or found
    among) cloud points, and every stage holds the same points in the same order, so the
    registered cloud's nearest points index them at every stage."""
    return cKDTree(res.registered).query(res.landmarks_registered.as_array())[1]
