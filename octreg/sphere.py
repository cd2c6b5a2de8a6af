"""Sphere fit of eq. 2 (seed 000), unbiased by retinal features.

Eq. 2 is a plain least-squares fit over all points. On a real retina the foveal pit, the optic
nerve head cup and the vessels are systematic departures from the sphere, not noise, and a plain
fit is pulled toward them (docs/notes.md#sphere-fit). The fit here therefore runs in three
steps:

1. algebraic start (Kåsa): |p|^2 = 2 c·p + (r^2 - |c|^2) solved linearly;
2. geometric refinement of eq. 2 by Gauss–Newton on (c, r) (four unknowns, well conditioned
   from the algebraic start: a hand-written step is faster than scipy's ``least_squares``,
   docs/notes.md#sphere-fit, and a test checks the two agree);
3. iteratively reweighted with Tukey's biweight on the residuals, its scale taken from their
   median absolute deviation and re-estimated at every step: a point whose residual exceeds
   ~4.7 robust standard deviations (a pit, a cup, a vessel ridge, a wire) gets weight zero, so
   features do not bias the sphere, while Gaussian noise keeps 95 % efficiency and no bias.

``robust=False`` gives eq. 2 exactly as printed, for comparison.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError, DegenerateFitError, InvalidCloudError
from .validation import as_count, as_points

_TUKEY_C = 4.685          # biweight tuning constant (95 % Gaussian efficiency)
_MAD_TO_SIGMA = 1.4826
_MIN_SCALE = 1e-7         # [m] floor of the robust scale, so exact data keep every point
_MAX_RADIUS_OVER_EXTENT = 1e3
_STEP_TOL = 1e-10         # [m] IRLS converges linearly; 0.1 nm is far below any use


@dataclass(frozen=True)
class Sphere:
    """A fitted sphere.

    center: (3,) [m]; radius [m]; rms: RMS of the radial residuals |p - c| - r over all points
    [m]; inlier_fraction: share of points with non-zero robust weight; inlier_rms [m].
    """

    center: np.ndarray
    radius: float
    rms: float
    inlier_fraction: float = 1.0
    inlier_rms: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "center", _sphere_center(self.center))
        for name in ("radius", "rms", "inlier_fraction", "inlier_rms"):
            value = getattr(self, name)
            if not (isinstance(value, numbers.Real) and np.isfinite(value) and value >= 0) \
                    or (name == "radius" and not value > 0):
                bound = "> 0" if name == "radius" else ">= 0"
                raise InvalidCloudError(f"Sphere.{name}: expected a finite real {bound}, "
                                        f"got {value!r}")

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Signed radial residuals |p - c| - r of (N, 3) points [m]; positive outside."""
        return np.linalg.norm(np.asarray(points) - self.center, axis=1) - self.radius


def fit_sphere(points, robust: bool = True, max_iterations: int = 100) -> Sphere:
    """Fit a sphere to (N >= 4, 3) points [m] (eq. 2), robust to features unless robust=False.

    Raises DegenerateFitError for collinear, coplanar or nearly planar points.
    """
    p = as_points(points, "fit_sphere points", min_points=4)
    if not isinstance(robust, (bool, np.bool_)):
        raise ConfigurationError(f"robust: expected True or False, got {robust!r}")
    max_iterations = as_count(max_iterations, "max_iterations")
    _check_spread(p)
    x = np.append(*_algebraic_fit(p))
    weights = np.ones(len(p))
    for _ in range(max_iterations):
        d = p - x[:3]
        dist = np.sqrt(np.einsum("ij,ij->i", d, d))
        res = dist - x[3]
        if robust:
            weights = _tukey_weights(res)
        step = _gauss_newton_step(d / dist[:, None], res, weights)
        x = x + step
        if np.abs(step).max() < _STEP_TOL:
            break
    if not (np.isfinite(x).all() and x[3] > 0):
        raise DegenerateFitError(f"fit_sphere: expected the fit to converge to a finite "
                                 f"sphere of radius > 0, got centre {x[:3]}, radius {x[3]}")
    return _summarise(p, x[:3], float(x[3]), weights, robust)


def _sphere_center(center) -> np.ndarray:
    """``center`` as a finite (3,) float64 array [m], else InvalidCloudError."""
    try:
        c = np.array(center, dtype=np.float64)
    except (TypeError, ValueError):
        c = np.full(1, np.nan)
    if c.shape != (3,) or not np.isfinite(c).all():
        raise InvalidCloudError(f"Sphere.center: expected a finite (3,) point [m], got "
                                f"{center!r:.200}")
    c.flags.writeable = False
    return c


def as_sphere(sphere, name: str) -> Sphere:
    """``sphere`` when it is a Sphere with a finite (3,) centre and radius > 0 [m], else
    InvalidCloudError."""
    ok = isinstance(sphere, Sphere) and np.shape(sphere.center) == (3,) \
        and np.isfinite(sphere.center).all() and np.isfinite(sphere.radius) and sphere.radius > 0
    if not ok:
        raise InvalidCloudError(f"{name}: expected an octreg.Sphere (fit_sphere) with a finite "
                                f"centre and radius > 0, got {sphere!r}")
    return sphere


def _gauss_newton_step(unit: np.ndarray, res: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted Gauss–Newton step of eq. 2 for (c, r); J = [-unit, -1]: the 4 x 4 normal
    equations J^T W J step = -J^T W res summed directly (no (N, 4) Jacobian)."""
    wu = unit * weights[:, None]
    A = np.empty((4, 4))
    A[:3, :3] = wu.T @ unit
    A[:3, 3] = A[3, :3] = wu.sum(axis=0)
    A[3, 3] = weights.sum()
    b = np.append(wu.T @ res, weights @ res)           # -J^T W res with J = [-unit, -1]
    step, *_ = np.linalg.lstsq(A, b, rcond=None)
    return step


def _check_spread(p: np.ndarray) -> None:
    """Reject point sets that cannot determine a sphere (collinear or planar)."""
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False)
    if s[0] == 0 or s[1] / s[0] < 1e-9:
        raise DegenerateFitError(
            f"fit_sphere: expected points spanning a surface, got collinear points "
            f"(singular values {s})")
    if s[2] / s[0] < 1e-9:
        raise DegenerateFitError(
            "fit_sphere: expected points on a curved surface, got coplanar points "
            "(a plane is a sphere of infinite radius)")


def _algebraic_fit(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Kåsa fit: linear least squares on |p|^2 = 2 c·p + k, r = sqrt(k + |c|^2)."""
    origin = p.mean(axis=0)
    q = p - origin                                   # centring keeps the system well scaled
    A = np.column_stack([2.0 * q, np.ones(len(q))])
    sol, *_ = np.linalg.lstsq(A, np.einsum("ij,ij->i", q, q), rcond=None)
    c = sol[:3]
    radius = float(np.sqrt(sol[3] + c @ c))
    extent = float(np.ptp(q, axis=0).max())
    if not np.isfinite(radius) or radius > _MAX_RADIUS_OVER_EXTENT * extent:
        raise DegenerateFitError(
            f"fit_sphere: points are nearly planar: radius {radius:.3g} m over an extent of "
            f"{extent:.3g} m (expected radius <= {_MAX_RADIUS_OVER_EXTENT:g} x extent)")
    return c + origin, radius


def _tukey_weights(res: np.ndarray) -> np.ndarray:
    """Tukey biweight w = (1 - (r / c s)^2)^2 inside c s, 0 outside; s from the MAD."""
    scale = max(_MAD_TO_SIGMA * np.median(np.abs(res - np.median(res))), _MIN_SCALE)
    u = res / (_TUKEY_C * scale)
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def _summarise(p, center, radius, weights, robust) -> Sphere:
    res = np.linalg.norm(p - center, axis=1) - radius
    inliers = weights > 0 if robust else np.ones(len(p), dtype=bool)
    if not inliers.any():
        raise DegenerateFitError(
            f"fit_sphere: expected points near one sphere, got none of {len(p)} within the "
            f"robust band of the fit (radius {radius:.3g} m, rms {np.sqrt(np.mean(res ** 2)):.3g} "
            "m): no sphere explains the points")
    return Sphere(
        center=center, radius=radius, rms=float(np.sqrt(np.mean(res ** 2))),
        inlier_fraction=float(inliers.mean()),
        inlier_rms=float(np.sqrt(np.mean(res[inliers] ** 2))),
    )
