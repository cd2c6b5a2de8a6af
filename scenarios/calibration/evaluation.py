"""Target errors of a calibration run in the layout of seed 001's Tables I and II.

Table I: mean absolute error per axis (U, V, W) and mean Euclidean norm (L2), in voxels and
µm; Table II: root mean square error ± standard deviation per axis and for L2, µm. The
paper's own figures fix the statistics: RMSE^2 = mean^2 + std^2 (population std of |e|), e.g.
board manual L2 24.7 µm mean, 5.9 µm std, 25.4 µm RMSE. Targets the run could not evaluate
(the detector found no tip) are NaN and counted, not averaged.

This module and ``annotator`` are where a calibration run reads the simulator's truth: the
exact needle tip of each volume (``true_tip``) and the true target errors (``target_errors``).
"""

from __future__ import annotations

import numpy as np

from sim.calibration.truth import TipTruth, tip_truth


def true_tip(scene, cscan) -> TipTruth:
    """The exact needle tip of a volume: outermost point in the world and as displayed."""
    return tip_truth(scene, cscan)


def target_errors(found: np.ndarray, shown: np.ndarray, world: np.ndarray, targets,
                  T_world_oct: np.ndarray) -> dict[str, np.ndarray]:
    """(K, 3) errors [m] on the oct axes U, V, W: ``found`` tip - pick (the paper's), exact
    displayed tip ``shown`` - pick, and the physical outermost needle point ``world`` - the
    pick's world point (``targets``: the picks, image and world)."""
    R_oct_world = np.linalg.inv(T_world_oct[:3, :3])          # true errors on the U, V, W axes
    return {"found": found - targets.image, "exact_tip": shown - targets.image,
            "true": (world - targets.world) @ R_oct_world.T}


def error_table(errors: np.ndarray, voxel: np.ndarray) -> dict:
    """Statistics of (K, 3) target errors [m] (oct axes U, V, W; NaN rows: not evaluated).

    Returns lists [U, V, W, L2]: mean_vox, mean_um, rmse_um, std_um; and l2_um (K,) per
    target (NaN: not evaluated), min/max_l2_um, n (evaluated) and n_missing.
    """
    e_all = np.asarray(errors, dtype=float).reshape(-1, 3)
    ok = np.isfinite(e_all).all(axis=1)
    e = e_all[ok]
    l2_all = np.where(ok, np.linalg.norm(np.nan_to_num(e_all), axis=1) * 1e6, np.nan)
    base = {"l2_um": l2_all.tolist(), "n": int(len(e)), "n_missing": int((~ok).sum())}
    if not len(e):
        nan4 = [float("nan")] * 4
        return base | {"mean_vox": nan4, "mean_um": nan4, "rmse_um": nan4, "std_um": nan4,
                       "min_l2_um": float("nan"), "max_l2_um": float("nan")}
    vox = np.column_stack([np.abs(e / voxel), np.linalg.norm(e / voxel, axis=1)])
    um = np.column_stack([np.abs(e), np.linalg.norm(e, axis=1)]) * 1e6
    return base | {"mean_vox": vox.mean(axis=0).tolist(), "mean_um": um.mean(axis=0).tolist(),
                   "rmse_um": np.sqrt(np.mean(um ** 2, axis=0)).tolist(),
                   "std_um": um.std(axis=0).tolist(), "min_l2_um": float(um[:, 3].min()),
                   "max_l2_um": float(um[:, 3].max())}


def detection_errors(found: np.ndarray, shown: np.ndarray) -> dict:
    """Automatic tip (K, 3) [m] against the true outermost visible point (K, 3) [m]: mean
    absolute error, bias (mean signed) and spread per axis [µm], largest L2 [µm], misses.
    A constant bias is absorbed by the calibration (the tool does not rotate); the spread is
    not."""
    d = (np.asarray(found, float) - np.asarray(shown, float)).reshape(-1, 3)
    ok = np.isfinite(d).all(axis=1)
    d = d[ok] * 1e6
    if not len(d):
        return {"n": 0, "n_missing": int((~ok).sum())}
    return {"mean_abs_um": np.abs(d).mean(axis=0).tolist(), "bias_um": d.mean(axis=0).tolist(),
            "std_um": d.std(axis=0).tolist(),
            "max_l2_um": float(np.linalg.norm(d, axis=1).max()), "n": int(len(d)),
            "n_missing": int((~ok).sum())}
