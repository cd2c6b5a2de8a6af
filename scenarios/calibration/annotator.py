"""The simulated annotator of seed 001's manual tip localisation: shown the exact displayed tip
(truth), he clicks the voxel nearest to it with Gaussian error per axis (his error model)."""

from __future__ import annotations

import numpy as np


def click(shown: np.ndarray, voxel: np.ndarray, sigma: float,
          rng: np.random.Generator) -> np.ndarray:
    """(3,) the clicked voxel [m], oct frame: ``shown`` (3,) [m] + N(0, sigma) per axis,
    rounded to the voxel grid ``voxel`` (3,) [m]."""
    aimed = shown + rng.normal(scale=sigma, size=3)
    return np.rint(aimed / voxel) * voxel
