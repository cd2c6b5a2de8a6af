"""The OCT -> robot map of seed 001 (sections II-D, III-B): x_robot = A x_oct + t from N pairs.

The needle tip is found in the OCT volume at N robot positions (nine in the paper; four points
in general position are the minimum, more do not help past nine). Points are taken in the oct
frame in metres (voxel index times voxel size, ``octreg.needle``), so A is dimensionless.

Two models: "affine" (A any 3x3, 12 parameters; it absorbs voxel-size and axis-skew errors)
and "similarity" (A = s R with R a proper rotation, 7 parameters; a mirrored oct frame needs
"affine"). The fit starts from the closed-form least-squares
solution (linear least squares; Umeyama's for the similarity) and refines it with
Levenberg-Marquardt (``scipy.optimize.least_squares(method="lm")``) on the robot-space
residuals, as the paper does. For this plain least-squares cost the closed forms already are
the minimisers, so LM polishes and confirms them; it matters when starting from another map
(``initial``, e.g. the previous calibration). Coordinates are centred and scaled before the fit
so the parameters are of order one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from .errors import (
    ConfigurationError,
    DegenerateFitError,
    InvalidCloudError,
    InvalidModelError,
    TooFewPointsError,
)
from .validation import as_count, as_nonnegative, as_points

MODELS = {"affine": 4, "similarity": 3}        # model -> minimum number of points
_RANK_RTOL = 1e-9                               # singular-value ratio below which rank drops
_LM_TOL = 1e-15


@dataclass(frozen=True)
class AffineMap:
    """x_b = A x_a + t, fitted from N point pairs (oct frame -> robot frame for a calibration).

    A: (3, 3); t: (3,) [m]; model: "affine" or "similarity"; residuals: (N, 3) [m],
    apply(fit sources) - fit targets; rmse: RMS of the residual norms [m]; condition: ratio of
    the largest to the smallest singular value of the centred source points (large: nearly
    coplanar for "affine", nearly collinear for "similarity"); nfev: LM residual evaluations.
    """

    A: np.ndarray
    t: np.ndarray
    model: str
    residuals: np.ndarray
    rmse: float
    condition: float = float("nan")
    nfev: int = 0

    def apply(self, points) -> np.ndarray:
        """Map (N, 3) source points [m] (oct frame) to (N, 3) target points [m] (robot frame)."""
        return as_points(points, "AffineMap.apply points") @ self.A.T + self.t

    def to_oct(self, points) -> np.ndarray:
        """Map (N, 3) robot points [m] back to the oct frame [m] (the exact inverse map)."""
        return self.inverse().apply(points)

    def inverse(self) -> AffineMap:
        """The inverse map x_a = A^-1 (x_b - t); its residuals are -A^-1 r at the fit points."""
        s = np.linalg.svd(self.A, compute_uv=False)
        if s[-1] <= _RANK_RTOL * s[0]:
            raise DegenerateFitError(
                f"AffineMap.inverse: expected an invertible A, got singular values {s}")
        A_inv = np.linalg.inv(self.A)
        res = -self.residuals @ A_inv.T
        return AffineMap(A=A_inv, t=-A_inv @ self.t, model=self.model, residuals=res,
                         rmse=_rmse(res), condition=self.condition, nfev=0)


def fit_affine_lm(oct_points, robot_points, model: str = "affine",
                  initial: AffineMap | None = None) -> AffineMap:
    """Fit x_robot = A x_oct + t to N pairs with Levenberg-Marquardt (seed 001, section II-D).

    oct_points: (N, 3) needle tips in the oct frame [m]; robot_points: (N, 3) robot tip
    positions [m]; model: "affine" (N >= 4 non-coplanar points) or "similarity" (N >= 3
    non-collinear points); initial: start LM from this map instead of the closed form.
    Raises InvalidModelError, InvalidCloudError (shapes, NaN), TooFewPointsError, and
    DegenerateFitError for coplanar / collinear configurations.
    """
    if not isinstance(model, str) or model not in MODELS:
        raise InvalidModelError(
            f"fit_affine_lm: expected model in {sorted(MODELS)}, got {model!r}")
    x = as_points(oct_points, "fit_affine_lm oct_points", min_points=MODELS[model])
    y = as_points(robot_points, "fit_affine_lm robot_points", min_points=MODELS[model])
    if x.shape != y.shape:
        raise InvalidCloudError(
            f"fit_affine_lm: expected as many robot points as oct points, got {len(y)} robot "
            f"points for {len(x)} oct points")
    condition = _check_spread(x, model, "oct_points")
    _check_spread(y, model, "robot_points")
    frame = _Normaliser(x, y)
    xn, yn = frame.forward(x, y)
    start = _closed_form(xn, yn, model) if initial is None else frame.to_normalised(initial)
    p0 = _pack(start[0], start[1], model)
    fit = least_squares(lambda p: _residuals(p, xn, yn, model, p0), _zero(p0, model),
                        method="lm", xtol=_LM_TOL, ftol=_LM_TOL, gtol=_LM_TOL)
    A, t = frame.back(*_unpack(fit.x, model, p0))
    res = x @ A.T + t - y
    return AffineMap(A=A, t=t, model=model, residuals=res, rmse=_rmse(res),
                     condition=condition, nfev=int(fit.nfev))


def calibration_positions(n: int, lower, upper, rng: np.random.Generator,
                          min_spread: float = 0.15, max_tries: int = 1000) -> np.ndarray:
    """n >= 4 robot positions (n, 3) [m] in general position inside the box [lower, upper].

    Latin-hypercube sample (one point per 1/n slab along each axis, jittered); a set is kept
    when the smallest singular value of its centred box-normalised coordinates over sqrt(n)
    is >= min_spread (a uniform cube gives about 0.29), so it is far from coplanar.
    """
    if as_count(n, "calibration_positions n", 0) < 4:
        raise TooFewPointsError(f"calibration_positions: expected an integer n >= 4, got {n!r}")
    if not isinstance(rng, np.random.Generator):
        raise ConfigurationError(
            f"calibration_positions: expected a numpy.random.Generator, got {type(rng).__name__}")
    as_nonnegative(min_spread, "min_spread")
    as_count(max_tries, "max_tries")
    lo, hi = _box(lower, upper)
    for _ in range(max_tries):
        q = (np.stack([rng.permutation(n) for _ in range(3)], axis=1) + rng.random((n, 3))) / n
        s = np.linalg.svd(q - q.mean(axis=0), compute_uv=False) / np.sqrt(n)
        if s[-1] >= min_spread:
            return lo + q * (hi - lo)
    raise DegenerateFitError(
        f"calibration_positions: expected a set of {n} points with spread >= {min_spread}, got "
        f"none in {max_tries} tries (lower min_spread)")


class _Normaliser:
    """Centre and scale both point sets: x' = (x - mx) / sx, y' = (y - my) / sy."""

    def __init__(self, x: np.ndarray, y: np.ndarray):
        self.mx, self.my = x.mean(axis=0), y.mean(axis=0)
        self.sx = float(np.sqrt(np.mean(np.sum((x - self.mx) ** 2, axis=1))))
        self.sy = float(np.sqrt(np.mean(np.sum((y - self.my) ** 2, axis=1))))

    def forward(self, x, y):
        return (x - self.mx) / self.sx, (y - self.my) / self.sy

    def back(self, B: np.ndarray, c: np.ndarray):
        """y' = B x' + c  ->  y = A x + t."""
        A = B * (self.sy / self.sx)
        return A, self.my + self.sy * c - A @ self.mx

    def to_normalised(self, m: AffineMap):
        if not isinstance(m, AffineMap):
            raise InvalidModelError(
                f"fit_affine_lm: expected initial to be an AffineMap, got {type(m).__name__}")
        B = m.A * (self.sx / self.sy)
        return B, (m.A @ self.mx + m.t - self.my) / self.sy


def _closed_form(x: np.ndarray, y: np.ndarray, model: str):
    """Least-squares (B, c) of centred points: lstsq for "affine", Umeyama for "similarity"."""
    if model == "affine":
        X = np.column_stack([x, np.ones(len(x))])
        sol, *_ = np.linalg.lstsq(X, y, rcond=None)
        return sol[:3].T, sol[3]
    U, D, Vt = np.linalg.svd(y.T @ x / len(x))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt))])
    R = U @ S @ Vt
    scale = float(np.trace(np.diag(D) @ S) / np.mean(np.sum(x * x, axis=1)))
    return scale * R, y.mean(axis=0) - scale * R @ x.mean(axis=0)


def _pack(B: np.ndarray, c: np.ndarray, model: str) -> np.ndarray:
    """Start parameters: "affine" [B (9), c (3)]; "similarity" [log s, R as rotvec (3), c (3)]."""
    if model == "affine":
        return np.concatenate([B.ravel(), c])
    scale = float(np.cbrt(np.linalg.det(B)))
    if not scale > 0:
        raise DegenerateFitError(
            f"fit_affine_lm: expected a similarity start with positive scale, got {scale}")
    R = Rotation.from_matrix(B / scale)
    return np.concatenate([[np.log(scale)], R.as_rotvec(), c])


def _zero(p0: np.ndarray, model: str) -> np.ndarray:
    """LM variables: the affine parameters themselves; for the similarity, increments about
    the start (d log s, rotvec of R R0^T, c), so the rotation stays far from its singularity."""
    if model == "affine":
        return p0
    return np.concatenate([[0.0, 0.0, 0.0, 0.0], p0[4:]])


def _unpack(p: np.ndarray, model: str, p0: np.ndarray):
    if model == "affine":
        return p[:9].reshape(3, 3), p[9:]
    R = Rotation.from_rotvec(p[1:4]) * Rotation.from_rotvec(p0[1:4])
    return np.exp(p0[0] + p[0]) * R.as_matrix(), p[4:]


def _residuals(p, x, y, model, p0) -> np.ndarray:
    B, c = _unpack(p, model, p0)
    return (x @ B.T + c - y).ravel()


def _check_spread(p: np.ndarray, model: str, name: str) -> float:
    """Rank test of the centred points; returns their condition s_max / s_min."""
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    need = 3 if model == "affine" else 2
    shape = "coplanar" if need == 3 else "collinear"
    if s[0] == 0 or s[need - 1] <= _RANK_RTOL * s[0]:
        raise DegenerateFitError(
            f"fit_affine_lm: expected {name} spanning {need} dimensions for the {model!r} model, "
            f"got {shape} points (singular values {s})")
    return float(s[0] / s[need - 1])


def _box(lower, upper) -> tuple[np.ndarray, np.ndarray]:
    """The corners (3,), (3,) [m] of the box, finite with lower < upper, or ConfigurationError."""
    try:
        lo, hi = np.asarray(lower, dtype=np.float64), np.asarray(upper, dtype=np.float64)
    except (TypeError, ValueError):
        lo = hi = np.full(1, np.nan)
    finite = np.isfinite(lo).all() and np.isfinite(hi).all()
    if lo.shape != (3,) or hi.shape != (3,) or not finite:
        raise ConfigurationError(
            f"calibration_positions: expected finite (3,) lower and upper corners [m], got "
            f"{lower!r}, {upper!r}")
    if not (hi > lo).all():
        raise ConfigurationError(
            f"calibration_positions: expected lower < upper on every axis, got {lo}, {hi}")
    return lo, hi


def _rmse(res: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(res * res, axis=1))))
