"""Ground-truth evaluation of a registration run: the only place where the simulator's exact
truth (the eye's true radius and fiducials, the OCT image <-> world map) meets a result."""

from __future__ import annotations

import numpy as np

from octreg import PipelineResult, to_zup


def true_fiducial_tre(result: PipelineResult, fiducials_source_true: np.ndarray,
                      fiducials_target_true: np.ndarray) -> np.ndarray:
    """Per-fiducial target registration error (K,) [m]: exact source-frame fiducials mapped by
    the registration (CC + pose) against their exact target-frame positions."""
    mapped = result.map_points(fiducials_source_true)
    return np.linalg.norm(mapped - np.asarray(fiducials_target_true), axis=1)


def truth_figures(result: PipelineResult, eye_truth, cscan) -> dict:
    """tre_um: the mean true TRE of the fiducials; radius_true_mm: the eye's true radius.
    ``eye_truth``: the scene's EyeTruth (world frame); ``cscan``: the OCT C-scan (its truth
    maps world points into the image)."""
    fid_oct = to_zup(cscan.truth.world_to_image(eye_truth.fiducials))
    tre = true_fiducial_tre(result, fid_oct, eye_truth.fiducials)
    return {"tre_um": float(tre.mean() * 1e6), "radius_true_mm": eye_truth.radius * 1e3}


def true_fiducials(eye_truth) -> np.ndarray:
    """(K, 3) the exact fiducial points, world frame [m] (for the recording)."""
    return np.asarray(eye_truth.fiducials)
