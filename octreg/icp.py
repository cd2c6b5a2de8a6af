"""Point-to-plane ICP, eq. 6 of seed 000, optionally coarse to fine.

Target normals come from open3d (``estimate_normals``, k nearest neighbours; their sign does not
matter to eq. 6). The Gauss–Newton loop itself is written here rather than calling open3d's
``registration_icp``, for three reasons: open3d reports neither the number of iterations nor the
normal equations, so it cannot say how well the correspondences constrain the six degrees of
freedom (on a near-spherical cap the rotation about the centre is almost free while open3d
reports fitness 1.0); it rebuilds its KD-tree on every call, where a coarse-to-fine schedule
needs one tree built once; and with the paper's 20 µm correspondence distance it does not
capture starting errors of a few hundred µm.

The problem is solved centred on the target centroid (the result folded back into T): far
from the origin (km) open3d's normals and the rotation columns of eq. 6 lose their precision.
One iteration is exactly open3d's on the centred clouds: nearest target point within the
correspondence distance for every source point, linearised eq. 6 solved for (alpha, beta,
gamma, tx, ty, tz), the update R_z(gamma) R_y(beta) R_x(alpha) applied on the left; the loop
stops after ``max_iterations`` or
when both the fitness and the inlier RMSE change by less than ``relative_fitness`` /
``relative_rmse`` (open3d's absolute-change test; RMSE in metres). A test checks it against
open3d's ``registration_icp`` on the same data.

Coarse to fine (``coarse_distance`` set; the default None runs the paper's single stage): the
correspondence distance halves from ``coarse_distance`` down to ``max_distance``, where the
final stage runs with the paper's criteria, coarse stages on a spatially uniform subsample of
the source.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from ._workers import query_workers
from .errors import ConfigurationError, DegenerateFitError, RegistrationFailedError
from .validation import (
    as_choice,
    as_count,
    as_nonnegative,
    as_points,
    as_positive,
    as_transform,
    transform_points,
)

_MIN_CORRESPONDENCES = 6
_CORRESPONDENCE_BUDGET = 5000
_COARSE_ITERATIONS = 30        # per coarse stage: open3d's default criteria
ON_FAILURE = ("raise", "keep")


@dataclass(frozen=True)
class ICPConfig:
    """Settings of ``icp_point_to_plane`` [m]; its keyword defaults are these field defaults.

    Seed 000's printed values: max_distance 20 µm, max_iterations 100, relative_rmse 1e-6, one
    stage (coarse_distance None). Library choices: relative_fitness 1e-6 (open3d's);
    coarse_distance: start of a schedule halving to max_distance
    (docs/notes.md#icp-coarse-schedule); max_source_points: source subsample (None: all);
    normal_neighbours: k of the target normals, open3d's usual 30 (fewer keep fine features,
    docs/notes.md#normals-on-sparse-clouds); min_motion [m]: a stage also ends when an update
    moves no source point farther (0: open3d's criteria alone); on_failure: "raise" a
    RegistrationFailedError when a stage finds too few correspondences, or "keep" the pose
    reached and say so in ``status`` (docs/notes.md#icp-on-failure).
    """

    max_distance: float = 20e-6
    max_iterations: int = 100
    relative_rmse: float = 1e-6
    relative_fitness: float = 1e-6
    coarse_distance: float | None = None
    max_source_points: int | None = 10000
    on_failure: str = "raise"
    normal_neighbours: int = 30
    min_motion: float = 0.1e-6

    def __post_init__(self):
        _check_config(self)


@dataclass(frozen=True)
class RegistrationResult:
    """Outcome of ``icp_point_to_plane``.

    T: (4, 4) T_target_source; fitness: share of source points with a target point within
    max_distance at T; rmse: RMS distance of those pairs [m]; iterations: Gauss–Newton updates
    over all stages; n_correspondences; information: (6, 6) normal matrix J^T J of eq. 6 at T in
    the coordinates (L*omega, t), L = RMS radius of the source about its centroid [m], so all
    six entries are lengths; singular_values: sqrt of its eigenvalues / n_correspondences,
    ascending (the residual change per metre of motion along each principal direction);
    condition_number: their max / min; weakest_direction: (6,) unit eigenvector of the smallest
    one — on a bare spherical cap, a rotation about the sphere centre; status: "ok", or why
    ICP stopped early (only with on_failure="keep": T is then the last pose reached; with too
    few correspondences at T, information and singular values are 0, the condition number
    inf and the weakest direction the first axis, every one being as weak); path: (K + 1, 4, 4)
    T_target_source at the start and after each of the K updates (for viewers).
    """

    T: np.ndarray
    fitness: float
    rmse: float
    iterations: int
    n_correspondences: int
    information: np.ndarray
    singular_values: np.ndarray
    condition_number: float
    weakest_direction: np.ndarray
    status: str = "ok"
    path: np.ndarray | None = None


@dataclass(frozen=True)
class _Stop:
    """When a stage ends: iterations, open3d's fitness / RMSE changes, largest point motion."""

    max_iterations: int
    fitness: float
    rmse: float
    motion: float


@dataclass(frozen=True)
class _Target:
    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree


_D = ICPConfig                  # its field defaults are icp_point_to_plane's


def icp_point_to_plane(src, tgt, T_init=None, max_distance: float = _D.max_distance,
                       max_iterations: int = _D.max_iterations,
                       relative_rmse: float = _D.relative_rmse,
                       relative_fitness: float = _D.relative_fitness,
                       coarse_distance: float | None = _D.coarse_distance,
                       max_source_points: int | None = _D.max_source_points,
                       normal_neighbours: int = _D.normal_neighbours,
                       min_motion: float = _D.min_motion,
                       on_failure: str = _D.on_failure) -> RegistrationResult:
    """Register (N, 3) ``src`` onto (M, 3) ``tgt`` [m] by point-to-plane ICP (eq. 6).

    T_init: (4, 4) T_target_source to start from (None: identity). The settings are
    ``ICPConfig``'s (its docstring); max_source_points=None uses the whole source, and on a
    sparse target more are kept, enough for ~5 000 expected correspondences at max_distance.
    Raises ConfigurationError for a bad setting and RegistrationFailedError (on_failure
    "raise") when a stage finds too few correspondences.
    """
    cfg = ICPConfig(max_distance=max_distance, max_iterations=max_iterations,
                    relative_rmse=relative_rmse, relative_fitness=relative_fitness,
                    coarse_distance=coarse_distance, max_source_points=max_source_points,
                    on_failure=on_failure, normal_neighbours=normal_neighbours,
                    min_motion=min_motion)
    src = as_points(src, "icp source", min_points=_MIN_CORRESPONDENCES)
    tgt = as_points(tgt, "icp target", min_points=max(_MIN_CORRESPONDENCES, 3))
    T = np.eye(4) if T_init is None else as_transform(T_init, "T_init")
    # centred on the target centroid: normals and eq. 6 keep their precision far from the
    # origin (km); T_target_source = D(ref) T_c D(-ref)
    ref = tgt.mean(axis=0)
    src, tgt, T = src - ref, tgt - ref, _translation(-ref) @ T @ _translation(ref)
    target = _prepare_target(tgt, cfg.normal_neighbours)
    path = [T]
    T, iterations, status = _coarse_to_fine(src, target, T, cfg, path)
    res = _evaluate(src, target, T, cfg.max_distance, iterations, status)
    back, forth = _translation(ref), _translation(-ref)
    return replace(res, T=back @ res.T @ forth, path=back @ np.stack(path) @ forth)


def _translation(t: np.ndarray) -> np.ndarray:
    """The (4, 4) translation by (3,) t [m]."""
    D = np.eye(4)
    D[:3, 3] = t
    return D


def _coarse_to_fine(src, target: _Target, T: np.ndarray, cfg: ICPConfig, path: list):
    """Every stage of the schedule from T; returns (T, Gauss–Newton updates, status); the
    pose after every update is appended to ``path``."""
    budget = _source_budget(target.points, cfg.max_distance, cfg.max_source_points)
    total, subsets = 0, {}
    for distance, n_points, iters in _schedule(cfg.max_distance, cfg.coarse_distance,
                                               cfg.max_iterations, budget):
        if n_points not in subsets:
            subsets[n_points] = _subsample(src, n_points)
        stop = _Stop(iters, cfg.relative_fitness, cfg.relative_rmse, cfg.min_motion)
        try:
            T, n = _icp_stage(subsets[n_points], target, T, distance, stop, path)
        except RegistrationFailedError as exc:
            if cfg.on_failure == "raise":
                raise
            return T, total, str(exc)
        total += n
    return T, total, "ok"


def _check_config(cfg: ICPConfig) -> None:
    """ConfigurationError for any ICPConfig field of the wrong type or out of range."""
    as_positive(cfg.max_distance, "max_distance", "a finite distance > 0 [m]")
    as_count(cfg.max_iterations, "max_iterations")
    as_nonnegative(cfg.relative_rmse, "relative_rmse", "a finite RMSE change >= 0 [m]")
    as_nonnegative(cfg.relative_fitness, "relative_fitness", "a finite fitness change >= 0")
    if cfg.coarse_distance is not None and as_positive(
            cfg.coarse_distance, "coarse_distance", "None or a finite distance > 0 [m]") \
            < cfg.max_distance:
        raise ConfigurationError(
            f"coarse_distance: expected None or >= max_distance ({cfg.max_distance} m), "
            f"got {cfg.coarse_distance}")
    if cfg.max_source_points is not None:
        as_count(cfg.max_source_points, "max_source_points", _MIN_CORRESPONDENCES)
    as_choice(cfg.on_failure, "on_failure", ON_FAILURE)
    as_count(cfg.normal_neighbours, "normal_neighbours", 3)
    as_nonnegative(cfg.min_motion, "min_motion", "a finite distance >= 0 [m]")


def _source_budget(tgt: np.ndarray, distance: float, max_source_points: int | None):
    """Source points to keep: max_source_points, raised on a sparse target so that about
    _CORRESPONDENCE_BUDGET source points expect a target point within ``distance``."""
    if max_source_points is None:
        return None
    extent = np.sort(np.ptp(tgt, axis=0))[::-1]
    hit_probability = len(tgt) * np.pi * distance ** 2 / max(extent[0] * extent[1], 1e-12)
    return max(int(max_source_points), int(np.ceil(_CORRESPONDENCE_BUDGET / hit_probability)))


def estimate_normals(points, neighbours: int = ICPConfig.normal_neighbours) -> np.ndarray:
    """Unit normals (N, 3) of an (N, 3) cloud [m] by open3d's PCA over k nearest neighbours."""
    points = as_points(points, "estimate_normals points", min_points=3)
    neighbours = as_count(neighbours, "neighbours", 3)
    _check_surface(points)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=neighbours))
    return np.asarray(pcd.normals).copy()


def _check_surface(points: np.ndarray) -> None:
    """DegenerateFitError for coincident or collinear points: open3d gives them the normal
    (0, 0, 1) whatever their direction, a silent default."""
    s = np.linalg.svd(points - points.mean(axis=0), compute_uv=False)
    if not s[1] > 1e-9 * s[0]:
        raise DegenerateFitError(f"estimate_normals: expected points spanning a surface, got "
                                 f"{len(points)} coincident or collinear points (singular "
                                 f"values {s})")


def _prepare_target(tgt: np.ndarray, neighbours: int) -> _Target:
    return _Target(tgt, estimate_normals(tgt, neighbours), cKDTree(tgt, balanced_tree=False))


def _schedule(max_distance, coarse_distance, max_iterations, max_source_points):
    """(distance, source size, iterations) per stage, coarse to fine; the last is the paper's."""
    stages = []
    if coarse_distance is not None:
        n_coarse = int(np.floor(np.log2(coarse_distance / max_distance) + 1e-9))
        coarse_points = None if max_source_points is None else max(max_source_points // 4, 500)
        for k in range(n_coarse, 0, -1):
            stages.append((max_distance * 2.0 ** k, coarse_points, _COARSE_ITERATIONS))
    stages.append((max_distance, max_source_points, int(max_iterations)))
    return stages


def _subsample(points: np.ndarray, n_max: int | None) -> np.ndarray:
    """At most about n_max points, the first of each cell of a uniform grid (deterministic)."""
    if n_max is None or len(points) <= n_max:
        return points
    extent = np.sort(np.ptp(points, axis=0))[::-1]
    cell = np.sqrt(extent[0] * extent[1] / n_max)
    while True:
        keys = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
        span = keys.max(axis=0) + 1
        flat = (keys[:, 0] * span[1] + keys[:, 1]) * span[2] + keys[:, 2]
        _, first = np.unique(flat, return_index=True)
        if len(first) <= n_max:
            return points[np.sort(first)]
        cell *= 1.1


def _correspondences(moved: np.ndarray, target: _Target, distance: float):
    """Nearest target index within ``distance`` for each moved source point; (mask, idx, d)."""
    d, idx = target.tree.query(moved, k=1, distance_upper_bound=distance,
                               workers=query_workers())
    ok = np.isfinite(d)
    return ok, idx[ok], d[ok]


def _icp_stage(src, target, T, distance, stop: _Stop, path: list):
    """One open3d-equivalent ICP run at a fixed correspondence distance; returns (T, updates),
    every pose appended to ``path``."""
    moved = transform_points(T, src)
    ok, idx, d = _correspondences(moved, target, distance)
    fitness, rmse = _fit_stats(ok, d)
    for it in range(stop.max_iterations):
        if len(idx) < _MIN_CORRESPONDENCES:
            raise RegistrationFailedError(
                f"icp: expected >= {_MIN_CORRESPONDENCES} correspondences within "
                f"{distance * 1e6:.0f} µm, got {len(idx)}; is T_init close enough?")
        update = _solve_update(moved[ok], target.points[idx], target.normals[idx])
        T = update @ T
        path.append(T)
        before, moved = moved, transform_points(update, moved)
        ok, idx, d = _correspondences(moved, target, distance)
        new_fitness, new_rmse = _fit_stats(ok, d)
        if (abs(new_fitness - fitness) < stop.fitness and abs(new_rmse - rmse) < stop.rmse) \
                or _max_motion(before, moved) < stop.motion:
            return T, it + 1
        fitness, rmse = new_fitness, new_rmse
    return T, stop.max_iterations


def _max_motion(before: np.ndarray, after: np.ndarray) -> float:
    """Largest displacement [m] of any source point in one update."""
    return float(np.sqrt(np.max(np.sum((after - before) ** 2, axis=1))))


def _fit_stats(ok: np.ndarray, d: np.ndarray) -> tuple[float, float]:
    if len(d) == 0:
        return 0.0, 0.0
    return float(ok.mean()), float(np.sqrt(np.mean(d * d)))


def _jacobian(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Rows d r / d(alpha, beta, gamma, t) of r = (a - b)·n for small motions, (K, 6)."""
    return np.hstack([np.cross(a, n), n])


def _solve_update(a: np.ndarray, b: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Linearised eq. 6: minimise sum((R a + t - b)·n)^2; returns the 4x4 update."""
    J = _jacobian(a, n)
    r = np.einsum("ij,ij->i", a - b, n)
    try:
        x, *_ = np.linalg.lstsq(J.T @ J, -J.T @ r, rcond=None)
    except np.linalg.LinAlgError:
        x = np.full(6, np.nan)
    if not np.isfinite(x).all():
        raise RegistrationFailedError(
            f"icp: expected a finite update of eq. 6, got {x} from {len(a)} correspondences "
            "(normal equations overflowed or singular beyond rounding)")
    update = np.eye(4)
    update[:3, :3] = Rotation.from_euler("ZYX", x[2::-1]).as_matrix()
    update[:3, 3] = x[3:]
    return update


def _evaluate(src, target, T, distance, iterations, status) -> RegistrationResult:
    """Fitness, RMSE and the conditioning of eq. 6 on the whole source at T."""
    moved = transform_points(T, src)
    ok, idx, d = _correspondences(moved, target, distance)
    fitness, rmse = _fit_stats(ok, d)
    if len(idx) < _MIN_CORRESPONDENCES:
        message = (f"icp: only {len(idx)} correspondences within {distance * 1e6:.0f} µm at "
                   "the end")
        if status == "ok":
            raise RegistrationFailedError(message)
        return RegistrationResult(T, fitness, rmse, iterations, len(idx), np.zeros((6, 6)),
                                  np.zeros(6), float("inf"), np.eye(6)[0], status)
    a = moved[ok]
    centroid = a.mean(axis=0)
    L = float(np.sqrt(np.mean(np.sum((a - centroid) ** 2, axis=1))))
    J = _jacobian(a - centroid, target.normals[idx])
    J[:, :3] /= L if L > 0 else 1.0                  # one point: rotation columns are 0
    H = J.T @ J
    evals, evecs = np.linalg.eigh(H)
    sv = np.sqrt(np.clip(evals, 0.0, None) / len(idx))
    cond = float(sv[-1] / sv[0]) if sv[0] > 0 else float("inf")
    return RegistrationResult(T=T, fitness=fitness, rmse=rmse, iterations=iterations,
                              n_correspondences=len(idx), information=H, singular_values=sv,
                              condition_number=cond, weakest_direction=evecs[:, 0],
                              status=status)
