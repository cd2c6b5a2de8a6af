"""Registration error measures: MFME (eq. 7), Chamfer distance (eq. 8), true TRE.

The Chamfer distance can be restricted to the z-axis-aligned cylinder of maximum radius in
which both clouds overlap (seed 000, after eq. 8): regions covered by one cloud only would
otherwise count as misregistration.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial import cKDTree

from ._workers import query_workers
from .errors import ConfigurationError, InvalidCloudError, TooFewPointsError
from .validation import as_points, as_positive, as_transform, transform_points

COVERAGE_CELL = 0.5e-3           # [m] footprint cell of the Chamfer crop's coverage test


def mfme(fiducials_a, fiducials_b) -> float:
    """Mean fiducial marker error (eq. 7) [m] between corresponding (N, 3) rows."""
    a = as_points(fiducials_a, "mfme fiducials_a")
    b = as_points(fiducials_b, "mfme fiducials_b")
    if a.shape != b.shape:
        raise InvalidCloudError(
            f"mfme: expected the same number of fiducials in both sets, got {len(a)} and {len(b)}")
    return float(np.mean(np.linalg.norm(a - b, axis=1)))


def target_registration_error(T_target_source: np.ndarray, true_src, true_tgt) -> np.ndarray:
    """Per-point distances (N,) [m] between true target points (N, 3) [m] and true source
    points (N, 3) [m] mapped by the (4, 4) rigid ``T_target_source``.

    Uses ground truth only: for evaluation, never inside the pipeline.
    """
    T = as_transform(T_target_source, "T_target_source")
    src = as_points(true_src, "true source points")
    tgt = as_points(true_tgt, "true target points")
    if src.shape != tgt.shape:
        raise InvalidCloudError(f"TRE: expected matching point sets, got {src.shape} and "
                                f"{tgt.shape}")
    return np.linalg.norm(transform_points(T, src) - tgt, axis=1)


def nearest_distances(a, b) -> np.ndarray:
    """For every point of a (N, 3), the distance to its nearest neighbour in b [m], (N,)."""
    a = as_points(a, "nearest_distances a")
    b = as_points(b, "nearest_distances b")
    return _tree(b).query(a, k=1, workers=query_workers())[0]


def _tree(points: np.ndarray) -> cKDTree:
    """A KD-tree for exact nearest neighbours; sliding-midpoint splits (``balanced_tree=False``)
    build in half the time and query about 30 % faster on thin surface clouds than median
    splits, with the same distances."""
    return cKDTree(points, balanced_tree=False)


def chamfer_distance(a, b, crop_radius=None, axis_xy=None, cell: float = COVERAGE_CELL) -> float:
    """Symmetric Chamfer distance (eq. 8) [m] of (N, 3) a and (M, 3) b.

    crop_radius: None (no crop), a radius [m], or "auto" (the largest radius about the axis
    that both clouds cover without an empty ``cell``). axis_xy: (2,) x, y of the z-parallel
    cylinder axis [m]; default the centre of the overlap of both clouds' x–y bounding boxes.
    """
    a = as_points(a, "chamfer a")
    b = as_points(b, "chamfer b")
    as_positive(cell, "cell", "a finite cell side > 0 [m]")
    if crop_radius is not None:
        a, b = crop_to_cylinder(a, b, crop_radius, axis_xy, cell)
    d_ab = _tree(b).query(a, k=1, workers=query_workers())[0]
    d_ba = _tree(a).query(b, k=1, workers=query_workers())[0]
    return float(0.5 * d_ab.mean() + 0.5 * d_ba.mean())       # eq. 8


def crop_to_cylinder(a, b, crop_radius="auto", axis_xy=None, cell: float = COVERAGE_CELL):
    """Both clouds cropped to the z-parallel cylinder; returns (a_cropped, b_cropped)."""
    a = as_points(a, "crop a")
    b = as_points(b, "crop b")
    check_crop_radius(crop_radius, allow_none=False)
    as_positive(cell, "cell", "a finite cell side > 0 [m]")
    axis = overlap_axis(a, b) if axis_xy is None else _axis_xy(axis_xy)
    radius = overlap_radius(a, b, axis, cell) if crop_radius == "auto" else float(crop_radius)
    if not radius > 0:
        raise InvalidCloudError(
            f"crop 'auto': expected both clouds to surround the axis at {axis} [m], got an "
            "empty sector around it (overlap radius 0): the clouds do not overlap there")
    ka = np.linalg.norm(a[:, :2] - axis, axis=1) <= radius
    kb = np.linalg.norm(b[:, :2] - axis, axis=1) <= radius
    if not ka.any() or not kb.any():
        raise TooFewPointsError(
            f"crop: expected points of both clouds within {radius * 1e3:.3f} mm of the axis "
            f"{axis}, got {int(ka.sum())} and {int(kb.sum())}")
    return a[ka], b[kb]


def check_crop_radius(crop_radius, allow_none: bool = True) -> None:
    """ConfigurationError unless ``crop_radius`` is "auto", a finite radius > 0 [m] or (when
    ``allow_none``) None."""
    if (crop_radius is None and allow_none) or (isinstance(crop_radius, str)
                                                and crop_radius == "auto"):
        return
    choices = "None, 'auto'" if allow_none else "'auto'"
    as_positive(crop_radius, "crop_radius", f"{choices} or a finite radius > 0 [m]")


def _axis_xy(axis_xy) -> np.ndarray:
    """axis_xy as a finite (2,) float64 [m], else ConfigurationError."""
    try:
        axis = np.asarray(axis_xy, dtype=np.float64)
    except (TypeError, ValueError):
        axis = np.full(1, np.nan)
    if axis.shape != (2,) or not np.isfinite(axis).all():
        raise ConfigurationError(f"axis_xy: expected a finite (2,) x, y [m], got {axis_xy!r}")
    return axis


def overlap_axis(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Centre (2,) of the intersection of the x–y bounding boxes of a and b [m]."""
    lo = np.maximum(a[:, :2].min(axis=0), b[:, :2].min(axis=0))
    hi = np.minimum(a[:, :2].max(axis=0), b[:, :2].max(axis=0))
    if (hi < lo).any():
        raise InvalidCloudError("crop: the clouds do not overlap in x–y")
    return 0.5 * (lo + hi)


def coverage_radius(points: np.ndarray, axis_xy: np.ndarray, cell: float = COVERAGE_CELL) -> float:
    """Largest radius about axis_xy inside which the cloud leaves no empty cell [m].

    The x–y plane is cut into square cells of side ``cell`` centred on the axis; the radius is
    the distance from the axis to the nearest point of the nearest empty cell, less half a cell
    (an occupied cell may be covered only in part). A sparse part (T2's spiral, coils 1 mm
    apart) does not count as coverage; a grid finer than the cell does. Only the cells that can
    hold the nearest empty one are formed (``_coverage_reach``): memory and work are O(N)
    whatever the cell or a stray point's distance.
    """
    points, axis_xy = as_points(points, "coverage points"), _axis_xy(axis_xy)
    cell = as_positive(cell, "cell", "a finite cell side > 0 [m]")
    with np.errstate(over="ignore"):                 # a tiny cell: far indices overflow to inf
        q = np.floor((points[:, :2] - axis_xy) / cell + 0.5)
    reach = _coverage_reach(q, len(points))
    idx = q[np.abs(q).max(axis=1) < reach].astype(np.int64)
    occupied = np.zeros((2 * reach + 1, 2 * reach + 1), dtype=bool)
    occupied[idx[:, 0] + reach, idx[:, 1] + reach] = True
    i, j = np.nonzero(~occupied)
    centre = np.column_stack([i - reach, j - reach]) * cell
    nearest = np.clip(np.abs(centre) - 0.5 * cell, 0.0, None)      # nearest point of the cell
    return float(max(np.linalg.norm(nearest, axis=1).min() - 0.5 * cell, 0.0))


def _coverage_reach(q: np.ndarray, n: int) -> int:
    """Half-width (cells) of the grid ``coverage_radius`` needs for (n, 2) cell indices q: one
    ring beyond the farthest point (the whole cloud, as before), capped where the nearest empty
    cell must lie. n points fill at most n cells, so some cell within Chebyshev ring k0,
    (2 k0 + 1)^2 > n, is empty, its nearest point within sqrt(2) k0 cells; no cell beyond that
    ring (+ a margin) can be nearer."""
    k0 = (math.isqrt(n) - 1) // 2 + 1
    cap = int(np.ceil(np.sqrt(2.0) * k0)) + 2
    farthest = float(np.abs(q).max()) if len(q) else 0.0
    return cap if farthest + 1 > cap else int(farthest) + 1


def overlap_radius(a, b, axis_xy, cell: float = COVERAGE_CELL) -> float:
    """The maximum cylinder radius [m] about the (2,) axis_xy [m] inside which both (N, 3)
    clouds a and b [m] overlap (``coverage_radius`` of each)."""
    return min(coverage_radius(a, axis_xy, cell), coverage_radius(b, axis_xy, cell))
