"""Small helpers for transforms: ``T_a_b`` (4, 4) maps frame-b points into frame a."""

from __future__ import annotations

import mujoco
import numpy as np


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (..., 3) [m] in frame b mapped by T_a_b into frame a."""
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (4,) (w, x, y, z) of a rotation matrix (3, 3)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).flatten())
    return q
