"""Ground-truth evaluation: the only place where the simulator's exact truth meets a result."""

from __future__ import annotations

import numpy as np

from octreg import PipelineResult


def true_fiducial_tre(result: PipelineResult, fiducials_source_true: np.ndarray,
                      fiducials_target_true: np.ndarray) -> np.ndarray:
    """Per-fiducial target registration error (K,) [m]: exact source-frame fiducials mapped by
    the registration (CC + pose) against their exact target-frame positions."""
    mapped = result.map_points(fiducials_source_true)
    return np.linalg.norm(mapped - np.asarray(fiducials_target_true), axis=1)
