"""Input checks shared by every octreg function: validate first, never guess a default.

open3d returns the identity for an empty cloud and silently drops NaN points; functions here
reject such input before any library sees it.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidCloudError, MissingLandmarkError, TooFewPointsError


def as_points(points, name: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a C-contiguous (N, 3) float64 array after checking it.

    Raises InvalidCloudError for a wrong shape or non-finite values and TooFewPointsError when
    N < ``min_points``.
    """
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidCloudError(f"{name}: expected an (N, 3) array of points, got shape {arr.shape}")
    if arr.shape[0] < min_points:
        raise TooFewPointsError(
            f"{name}: expected at least {min_points} points, got {arr.shape[0]}")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise InvalidCloudError(
            f"{name}: expected finite coordinates, got {int(bad.sum())} rows with NaN/inf "
            f"(first at row {first})")
    return np.ascontiguousarray(arr)


def as_vector3(value, name: str) -> np.ndarray:
    """Return ``value`` as a finite (3,) float64 vector or raise MissingLandmarkError."""
    if value is None:
        raise MissingLandmarkError(f"{name}: expected a (3,) point [m], got None")
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise MissingLandmarkError(f"{name}: expected a finite (3,) point [m], got {arr!r}")
    return arr


def as_voxel_size(voxel_size) -> np.ndarray:
    """(du, dv, dw) [m] of a (U, V, W) volume, finite and positive, as float64."""
    size = np.asarray(voxel_size, dtype=np.float64)
    if size.shape != (3,) or not np.isfinite(size).all() or not (size > 0).all():
        raise InvalidCloudError(
            f"voxel_size: expected three finite positive sizes [m], got {voxel_size!r}")
    return size


def as_transform(T, name: str = "T") -> np.ndarray:
    """Return a 4x4 rigid transform as float64 after checking shape, finiteness and last row."""
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4) or not np.isfinite(arr).all():
        raise InvalidCloudError(f"{name}: expected a finite 4x4 transform, got shape {arr.shape}")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0]):
        raise InvalidCloudError(f"{name}: expected last row [0 0 0 1], got {arr[3]}")
    R = arr[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0:
        raise InvalidCloudError(f"{name}: expected a rotation in the upper-left 3x3 block")
    return arr


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply the 4x4 transform ``T_a_b`` to (N, 3) points in frame b; returns them in frame a."""
    return points @ T[:3, :3].T + T[:3, 3]
