"""Ellipsoid fit of a retina cap: seed 000's proposed refinement of the sphere of eq. 2.

Model: a geometric ellipsoid |diag(1/axes) R^T (p - center)| = 1 (nine unknowns), one
principal axis (column 2 of R) along the cap's axis — from the centre toward the cap, the retina
side — the other two in the tangent plane. Not a general quadric: on a cap 10–16 mm across on
a 9–30 mm radius a 10-coefficient algebraic quadric is ill-conditioned and fits hyperboloids
and cylinders as well as ellipsoids. Even the ellipsoid is only partly determined by a cap.
Measured on 10 mm caps of 60 000 points, 5 µm noise, 1 % outliers, semi-axes 3–10 % apart
(20 seeds; the tests use 20 000 points and bounds twice these):

* well: the surface over the cap, hence the two principal curvatures there
  (``vertex_curvatures``: within 0.05 %) and their directions (the largest axis' within 0.2°);
* weakly: axes[2], the semi-axis along the cap's axis (with the curvatures fixed it enters the
  surface at fourth order about the vertex: sd 16 µm, twice the others'), and the tilt of that
  axis (third order, times the axes' spread: within 1.6°). On the flattened OCT display
  (radius 20–30 mm, no ellipsoid: a fan scan is no affine map) axes[2] is not determined at
  all: unregularised it runs off to 2.7 m, 107 sphere radii, while the inlier RMS improves by
  0.35 µm (4.0 -> 3.7 µm).

Hence a weak prior toward the sphere, as extra least-squares rows in units of the robust
residual scale: axes[2] toward the sphere radius (relative sigma ``axial_sigma``, default 0.1),
the axis toward the sphere's cap axis, sphere centre -> cloud mean (``tilt_sigma``, 0.1 rad).
Where the data determine them it moves them by less than their noise; on the display the
misfit still pulls axes[2] to ~3 sphere radii, and the fitted surface differs from the
unregularised one by 0.3 µm RMS (1.6 µm at most). In the correction axes[2] mainly places the
centre toward which the lines of eq. 3 run.

Solver (``octreg._ellipsoid_lm``): Levenberg–Marquardt with geodesic acceleration, reweighted
with Tukey's biweight as in ``fit_sphere`` (outliers, pits and cups do not pull it), in
parameters anchored on the cap so that the weak directions are nearly straight; converged when
a step moves the surface by < 10 nm at every inlier. Start: ``fit_sphere`` on a subset of at
most 4 000 points, its in-plane axes from a quadratic fit of the sphere's residuals. Stages:
(1) the subset with the robust scale held at least at the sphere's — a scale taken from a
half-fitted ellipsoid would reject the rim, where the ellipsoid departs from the sphere, and
lock the fit there; (2) the subset, scale at least that of stage 1's fit; (3) all points, scale
at least that of stage 2's fit on them (a floor rather than re-estimated freely: on a cloud
that is no ellipsoid the free scale would peel off the rim for dozens of iterations).

Residual: the first-order geometric distance (s - 1) / |grad s|, s = |diag(1/axes) R^T y|:
exactly |p - c| - r for a sphere, within 1e-4 of the true distance up to 1 mm off these
near-spherical ellipsoids.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import numpy as np

from ._ellipsoid_lm import MIN_SCALE, residuals, robust_scale, solve, tukey
from .errors import ConfigurationError, DegenerateFitError, InvalidCloudError
from .sphere import Sphere, as_sphere, fit_sphere
from .validation import as_count, as_points, as_positive

_SUBSET_POINTS = 4000     # the start and stage 1 use at most this many points (strided)


@dataclass(frozen=True)
class Ellipsoid:
    """An ellipsoid |diag(1/axes) rotation^T (p - center)| = 1.

    center (3,) [m]; axes (3,) semi-axes [m]; rotation (3, 3), columns the principal axes in the
    cloud's frame (right-handed; from ``fit_ellipsoid``: column 2 the axis nearest the cap's,
    pointing from the centre toward the cap, axes[0] >= axes[1]); rms: RMS of the first-order
    geometric residuals over all points [m]; inlier_fraction: share of points with non-zero
    robust weight; inlier_rms [m].
    """

    center: np.ndarray
    axes: np.ndarray
    rotation: np.ndarray
    rms: float = 0.0
    inlier_fraction: float = 1.0
    inlier_rms: float = 0.0

    def __post_init__(self):
        for name, shape in (("center", (3,)), ("axes", (3,)), ("rotation", (3, 3))):
            object.__setattr__(self, name, _frozen_array(getattr(self, name), shape, name))
        _check_fields(self)

    @classmethod
    def from_sphere(cls, sphere: Sphere) -> "Ellipsoid":
        """The sphere as an ellipsoid of three equal semi-axes (rotation: identity)."""
        s = as_sphere(sphere, "Ellipsoid.from_sphere sphere")
        return cls(s.center, np.full(3, s.radius), np.eye(3), s.rms, s.inlier_fraction,
                   s.inlier_rms)

    @property
    def form(self) -> np.ndarray:
        """The (3, 3) quadratic form Q [1/m^2]: y^T Q y = 1 on the surface, y = p - center."""
        return (self.rotation / self.axes ** 2) @ self.rotation.T

    @property
    def vertex_curvatures(self) -> np.ndarray:
        """Principal curvatures (2,) [1/m] at the vertex center + axes[2] rotation[:, 2],
        along rotation[:, 0] and rotation[:, 1]: axes[2] / axes[:2]**2."""
        return self.axes[2] / self.axes[:2] ** 2

    def residuals(self, points) -> np.ndarray:
        """Signed first-order geometric distances (N,) [m] of (N, 3) points, > 0 outside."""
        p = as_points(points, "Ellipsoid.residuals points")
        return residuals(np.ascontiguousarray(p.T), self.center, self.axes, self.rotation)


def fit_ellipsoid(points, robust: bool = True, max_iterations: int = 100,
                  axial_sigma: float = 0.1, tilt_sigma: float = 0.1) -> Ellipsoid:
    """Fit an ellipsoid to a retina cap of (N >= 9, 3) points [m], robust unless robust=False.

    axial_sigma: relative prior sigma of axes[2] about the sphere radius; tilt_sigma [rad]:
    prior sigma of the cap axis about the sphere's; max_iterations: per stage (module
    docstring). Raises DegenerateFitError for collinear, planar or nearly planar points and
    when the fit leaves the ellipsoids, ConfigurationError for bad settings.
    """
    p = as_points(points, "fit_ellipsoid points", min_points=9)
    if not isinstance(robust, (bool, np.bool_)):
        raise ConfigurationError(f"robust: expected True or False, got {robust!r}")
    max_iterations = as_count(max_iterations, "max_iterations")
    sigmas = (as_positive(axial_sigma, "axial_sigma", "a relative sigma > 0"),
              as_positive(tilt_sigma, "tilt_sigma", "a sigma > 0 [rad]"))
    PT = np.ascontiguousarray(p.T)
    x, weights = _staged(PT, sigmas, robust, max_iterations)
    return _summarise(PT, *_principal(p.mean(axis=0), x[0], _form(*x[1:])), weights, robust)


def _staged(PT, sigmas, robust, max_iterations):
    """The start and the three stages of the module docstring; returns (x, weights)."""
    sub = np.ascontiguousarray(PT[:, ::max(1, PT.shape[1] // _SUBSET_POINTS)])
    try:
        s = fit_sphere(sub.T)
    except DegenerateFitError as err:
        raise DegenerateFitError(f"fit_ellipsoid: no sphere to start from: {err}") from None
    axis = sub.mean(axis=1) - s.center                 # the cap's axis: centre -> cap
    prior = (s.radius, _frame_about(axis / np.linalg.norm(axis))) + sigmas
    x, scale = _in_plane_start(sub.T, s, prior[1])
    for stage, data in enumerate((sub, sub, PT)):
        if stage:
            scale = robust_scale(residuals(data, *x))  # the floor of this stage's scale
        x, weights = solve(data, x, prior, (robust, scale), max_iterations)
    return x, weights


def as_ellipsoid(ellipsoid, name: str) -> Ellipsoid:
    """``ellipsoid`` when it is an Ellipsoid, else InvalidCloudError."""
    if not isinstance(ellipsoid, Ellipsoid):
        raise InvalidCloudError(f"{name}: expected an octreg.Ellipsoid (fit_ellipsoid or "
                                f"Ellipsoid.from_sphere), got {ellipsoid!r:.200}")
    return ellipsoid


def _frozen_array(value, shape: tuple, name: str) -> np.ndarray:
    """``value`` as a finite read-only float64 array of ``shape``, else InvalidCloudError."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        arr = np.full(1, np.nan)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise InvalidCloudError(f"Ellipsoid.{name}: expected a finite {shape} array, got "
                                f"{value!r:.200}")
    arr.flags.writeable = False
    return arr


def _check_fields(e: Ellipsoid) -> None:
    """InvalidCloudError unless the semi-axes are > 0, the rotation proper and the statistics
    finite reals >= 0."""
    R = e.rotation
    if not (e.axes > 0).all() or not np.allclose(R.T @ R, np.eye(3), atol=1e-9) \
            or np.linalg.det(R) < 0:
        raise InvalidCloudError(f"Ellipsoid: expected semi-axes > 0 [m] and a proper "
                                f"rotation, got axes {e.axes}, rotation {R.tolist()}")
    for name in ("rms", "inlier_fraction", "inlier_rms"):
        value = getattr(e, name)
        if not (isinstance(value, numbers.Real) and np.isfinite(value) and value >= 0):
            raise InvalidCloudError(f"Ellipsoid.{name}: expected a finite real >= 0, "
                                    f"got {value!r}")


def _frame_about(n: np.ndarray) -> np.ndarray:
    """A right-handed rotation whose third column is the unit vector n."""
    e1 = np.cross(np.eye(3)[np.argmin(np.abs(n))], n)
    e1 /= np.linalg.norm(e1)
    return np.column_stack([e1, np.cross(n, e1), n])


def _form(axes, R) -> np.ndarray:
    """The quadratic form (3, 3) [1/m^2] of semi-axes and rotation."""
    return (R / axes ** 2) @ R.T


def _in_plane_start(p, s: Sphere, R0: np.ndarray):
    """(center, axes, R) to start from: the sphere, its in-plane axes from its residuals, and
    the sphere's robust residual scale [m]. To first order about the sphere res = d^T D d (d
    the direction cosines), and the 2x2 block of D about the cap axis holds axes[:2] - r and
    their directions. Starting from the sphere itself would sit on a saddle (no direction
    preferred)."""
    y = (p - s.center) @ R0
    rho = np.linalg.norm(y, axis=1, keepdims=True)
    d, res = y / rho, rho[:, 0] - s.radius
    scale = max(robust_scale(res), MIN_SCALE)
    w = np.sqrt(tukey(res / scale))[:, None]
    A = np.column_stack([np.ones(len(d)), d[:, 0], d[:, 1], d[:, 0] ** 2,
                         2.0 * d[:, 0] * d[:, 1], d[:, 1] ** 2])
    k = np.linalg.lstsq(A * w, res * w[:, 0], rcond=None)[0]
    vals, vecs = np.linalg.eigh(np.array([[k[3], k[4]], [k[4], k[5]]]))
    R = R0.copy()
    R[:, :2] = R0[:, :2] @ (vecs * [np.linalg.det(vecs), 1.0])
    axes = np.append(np.maximum(s.radius + vals, 0.5 * s.radius), s.radius)
    return (s.center.copy(), axes, R), scale


def _principal(toward, center, Q):
    """(center, axes, R) of the form: column 2 the principal axis nearest the direction
    centre -> ``toward`` and pointing that way, the others by decreasing semi-axis."""
    vals, vecs = np.linalg.eigh(Q)
    k = int(np.argmax(np.abs(vecs.T @ (toward - center))))
    order = [m for m in range(3) if m != k] + [k]     # eigh: increasing, so axes decreasing
    R = vecs[:, order] * np.sign(vecs[:, k] @ (toward - center))
    R[:, 0] *= np.linalg.det(R)
    return center, 1.0 / np.sqrt(vals[order]), R


def _summarise(PT, center, axes, R, weights, robust) -> Ellipsoid:
    if not (np.isfinite(center).all() and np.isfinite(axes).all()):
        raise DegenerateFitError(f"fit_ellipsoid: expected the fit to converge to a finite "
                                 f"ellipsoid, got centre {center}, semi-axes {axes}")
    res = residuals(PT, center, axes, R)
    inliers = weights > 0 if robust else np.ones(len(res), dtype=bool)
    if not inliers.any():
        raise DegenerateFitError(f"fit_ellipsoid: expected points near one ellipsoid, got "
                                 f"none of {len(res)} within the robust band of the fit")
    return Ellipsoid(center, axes, R, float(np.sqrt(np.mean(res ** 2))),
                     float(inliers.mean()), float(np.sqrt(np.mean(res[inliers] ** 2))))
