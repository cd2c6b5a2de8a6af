"""Input checks shared by every octreg function: validate first, never guess a default.

open3d returns the identity for an empty cloud and silently drops NaN points; functions here
reject such input before any library sees it. Data (points, vectors, transforms) raise
InvalidCloudError / MissingLandmarkError; parameters raise ConfigurationError.
"""

from __future__ import annotations

import numbers

import numpy as np

from .errors import ConfigurationError, InvalidCloudError, MissingLandmarkError, TooFewPointsError


def _float_array(value, name: str, error: type, expected: str) -> np.ndarray:
    """``value`` as a float64 array, or ``error`` when numpy cannot read it as numbers."""
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise error(f"{name}: expected {expected}, got {value!r:.200}") from None


def as_points(points, name: str = "points", min_points: int = 1) -> np.ndarray:
    """Return ``points`` as a C-contiguous (N, 3) float64 array after checking it.

    Raises InvalidCloudError for a wrong shape, non-numbers or non-finite values and
    TooFewPointsError when N < ``min_points``.
    """
    arr = _float_array(points, name, InvalidCloudError, "an (N, 3) array of points")
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InvalidCloudError(f"{name}: expected an (N, 3) array of points, "
                                f"got shape {arr.shape}")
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
    arr = _float_array(value, name, MissingLandmarkError, "a finite (3,) point [m]")
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise MissingLandmarkError(f"{name}: expected a finite (3,) point [m], got {arr!r}")
    return arr


def as_voxel_size(voxel_size) -> np.ndarray:
    """(du, dv, dw) [m] of a (U, V, W) volume, finite and positive, as float64."""
    expected = "three finite positive sizes [m]"
    size = _float_array(voxel_size, "voxel_size", InvalidCloudError, expected)
    if size.shape != (3,) or not np.isfinite(size).all() or not (size > 0).all():
        raise InvalidCloudError(f"voxel_size: expected {expected}, got {voxel_size!r}")
    return size


def as_transform(T, name: str = "T") -> np.ndarray:
    """Return a 4x4 rigid transform as float64 after checking shape, finiteness and last row."""
    arr = _float_array(T, name, InvalidCloudError, "a finite 4x4 transform")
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


def _is_real(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def as_real(value, name: str, expected: str = "a finite real number") -> float:
    """``value`` as a float when it is a finite real (bools, strings, None excluded), else
    ConfigurationError "<name>: expected <expected>, got <value>"."""
    if not (_is_real(value) and np.isfinite(value)):
        raise ConfigurationError(f"{name}: expected {expected}, got {value!r}")
    return float(value)


def as_positive(value, name: str, expected: str = "a finite real > 0") -> float:
    """``value`` as a float when it is a finite real > 0, else ConfigurationError."""
    if not (_is_real(value) and np.isfinite(value) and value > 0):
        raise ConfigurationError(f"{name}: expected {expected}, got {value!r}")
    return float(value)


def as_nonnegative(value, name: str, expected: str = "a finite real >= 0") -> float:
    """``value`` as a float when it is a finite real >= 0, else ConfigurationError."""
    if not (_is_real(value) and np.isfinite(value) and value >= 0):
        raise ConfigurationError(f"{name}: expected {expected}, got {value!r}")
    return float(value)


def as_count(value, name: str, minimum: int = 1, maximum: int | None = None) -> int:
    """``value`` as an int when it is an integer (not a bool) in [minimum, maximum], else
    ConfigurationError."""
    ok = isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))
    if not ok or value < minimum or (maximum is not None and value > maximum):
        bounds = f">= {minimum}" if maximum is None else f"in [{minimum}, {maximum}]"
        raise ConfigurationError(f"{name}: expected an integer {bounds}, got {value!r}")
    return int(value)


def as_choice(value, name: str, choices) -> str:
    """``value`` when it is one of ``choices`` (strings), else ConfigurationError naming them."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigurationError(f"{name}: expected one of {list(choices)}, got {value!r}")
    return value
