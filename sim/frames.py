"""Small helpers for transforms: ``T_a_b`` (4, 4) maps frame-b points into frame a."""

from __future__ import annotations

import mujoco
import numpy as np

from .errors import ConfigurationError, SimError

_RIGID_TOL = 1e-9           # orthonormality of the rotation block, last row 0 0 0 1


def as_transform(T, name: str, error: type[SimError] = ConfigurationError) -> np.ndarray:
    """A float64 copy (4, 4) of the rigid transform ``T``, checked: finite, last row 0 0 0 1,
    an orthonormal rotation block with det +1. Raises ``error`` naming ``name`` otherwise."""
    T = np.array(T, dtype=float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise error(f"{name}: expected a finite (4, 4) transform, got shape {T.shape}")
    R = T[:3, :3]
    if (not np.allclose(R @ R.T, np.eye(3), atol=_RIGID_TOL) or np.linalg.det(R) < 0
            or not np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], rtol=0.0, atol=_RIGID_TOL)):
        raise error(f"{name}: expected a rigid transform (orthonormal rotation, det +1, last "
                    f"row 0 0 0 1), got\n{T}")
    return T


def as_vector(v, name: str, error: type[SimError] = ConfigurationError,
              unit: bool = False) -> np.ndarray:
    """A float64 copy (3,) of the finite vector ``v`` (a position [m] or a direction); unit=True
    also requires it nonzero and returns it normalised. Raises ``error`` naming ``name``."""
    v = np.array(v, dtype=float)
    if v.shape != (3,) or not np.isfinite(v).all():
        raise error(f"{name}: expected a finite (3,) vector, got shape {v.shape}: {v}")
    if unit:
        norm = np.linalg.norm(v)
        if norm == 0:
            raise error(f"{name}: expected a nonzero direction, got {v}")
        v /= norm
    return v


def apply(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (..., 3) [m] in frame b mapped by T_a_b into frame a."""
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """MuJoCo quaternion (4,) (w, x, y, z) of a rotation matrix (3, 3)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).flatten())
    return q
