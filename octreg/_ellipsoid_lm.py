"""Levenberg–Marquardt solver of ``fit_ellipsoid`` (the model and its prior: octreg.ellipsoid).

Parameters x = (center (3,), axes (3,), R (3, 3)); points as a (3, N) array ``PT`` (rows x, y,
z: contiguous, so the per-point arithmetic runs on rows, in place). Steps are taken in
parameters anchored on the cap — the point where the line centre -> cloud mean meets the
surface (3), the curvatures axes[2] / axes[:2]**2 (2), axes[2] (1) and a rotation about that
point (3) — and bent by the geodesic acceleration: both keep the solver from crawling along the
curved valley of the weakly determined axial semi-axis and tilt. Damping follows Nielsen's
gain-ratio rule (a plain x10 / /10 rule oscillates along that valley when the cloud is no exact
ellipsoid); convergence is judged on the surface, not on the parameters.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .sphere import _TUKEY_C

STEP_TOL = 1e-8           # [m] converged when a step moves the surface less at every point
MIN_SCALE = 1e-7          # [m] floor of the robust scale (as fit_sphere)
_MU_START = 1e-6          # damping to start from, relative to diag(J^T W J)
_MAD_TO_SIGMA = 1.4826
_SKEW = np.array([[[0, 0, 0], [0, 0, -1], [0, 1, 0]], [[0, 0, 1], [0, 0, 0], [-1, 0, 0]],
                  [[0, -1, 0], [1, 0, 0], [0, 0, 0]]], dtype=float)     # [e_m]x


def solve(PT, x, prior, robust, max_iterations):
    """Levenberg–Marquardt from x, reweighted with Tukey's biweight at every step as in
    ``fit_sphere``; prior = (sphere radius, cap frame R0, axial sigma, tilt sigma [rad]);
    robust = (on, least robust scale [m]). Returns (x, weights (N,))."""
    mu, weights, mean = _MU_START, np.ones(PT.shape[1]), PT.mean(axis=1)
    for _ in range(max_iterations):
        r, J = residuals_jacobian(PT, *x)
        weights, scale = _weights(r, *robust)
        x, mu, moved = _lm_step(PT, mean, x, (r, J, weights, scale), prior, mu)
        if moved < STEP_TOL:
            break
    return x, weights


def residuals(PT, center, axes, R) -> np.ndarray:
    """First-order geometric residuals (s - 1) s / |y / axes^2| (N,) [m], y = R^T (p - c) and
    s = |y / axes|: (s - 1) / |grad s|, exactly |p - c| - r for a sphere."""
    y = R.T @ (PT - center[:, None])
    y /= axes[:, None]
    s = np.sqrt(np.einsum("ij,ij->j", y, y))
    y /= axes[:, None]
    return (s - 1.0) * s / np.sqrt(np.einsum("ij,ij->j", y, y))


def residuals_jacobian(PT, center, axes, R):
    """Residuals (N,) and their exact Jacobian (9, N) in (center, axes, body rotation w,
    R -> R Rot(w)). Exact, not Gauss–Newton's usual (s - 1)-free one: along the weak
    directions the leading terms cancel and the normaliser's derivative is what is left."""
    ia = (1.0 / axes)[:, None]
    y = R.T @ (PT - center[:, None])
    h = y * (ia * ia)                                  # y / a^2: grad of s^2 / 2
    s = np.sqrt(np.einsum("ij,ij->j", y * ia, y * ia))
    H = np.sqrt(np.einsum("ij,ij->j", h, h))
    r = (s - 1.0) * s / H
    alpha, beta = (2.0 * s - 1.0) / (H * s), r / (H * H)
    v = h * alpha                                      # dr/dy = alpha h - beta h / a^2
    v -= beta * (h * (ia * ia))
    J = np.empty((9, PT.shape[1]))
    np.matmul(-R, v, out=J[:3])
    J[3:6] = h * h                                     # dr/da = (2 beta h^2 - alpha q^2) / a
    J[3:6] *= 2.0 * beta
    J[3:6] -= alpha * (h * h) / (ia * ia)
    J[3:6] *= ia
    for m, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):   # v x y: y moves by y x w
        np.multiply(v[i], y[j], out=J[6 + m])
        J[6 + m] -= v[j] * y[i]
    return r, J


def robust_scale(r: np.ndarray) -> float:
    """Residual scale [m] from the median absolute deviation."""
    return _MAD_TO_SIGMA * float(np.median(np.abs(r - np.median(r))))


def tukey(u: np.ndarray) -> np.ndarray:
    """Tukey's biweight of residuals u in units of the scale."""
    u = u / _TUKEY_C
    return np.where(np.abs(u) < 1.0, (1.0 - u * u) ** 2, 0.0)


def _weights(r: np.ndarray, robust: bool, least_scale: float):
    """Tukey weights (or ones) at scale max(MAD scale, least_scale), and that scale [m], the
    unit of the prior rows."""
    if not robust:
        return np.ones(len(r)), max(float(np.sqrt(np.mean(r * r))), MIN_SCALE)
    scale = max(robust_scale(r), least_scale, MIN_SCALE)
    return tukey(r / scale), scale


def _prior_rows(axes, R, prior, scale):
    """Prior residuals (3,) and Jacobian (3, 9) in (center, axes, w), in units of ``scale``:
    axes[2] toward the sphere radius (relative sigma), the axis R[:, 2] toward the sphere's
    cap axis R0[:, 2] (its two tilt components, sigma [rad])."""
    radius, R0, axial_sigma, tilt_sigma = prior
    k_axial, k_tilt = scale / (axial_sigma * radius), scale / tilt_sigma
    J = np.zeros((3, 9))
    J[0, 5] = k_axial
    J[1:, 6] = -k_tilt * (R0[:, :2].T @ R[:, 1])      # d R[:, 2] / d w_1 = -R[:, 1]
    J[1:, 7] = k_tilt * (R0[:, :2].T @ R[:, 0])       # d R[:, 2] / d w_2 = +R[:, 0]
    return np.append(k_axial * (axes[2] - radius), k_tilt * (R0[:, :2].T @ R[:, 2])), J


def _anchor(mean: np.ndarray, x):
    """Body direction b (3,) of the cloud's mean seen from the centre, and the anchor point
    (3,) [m] where that line meets the ellipsoid."""
    center, axes, R = x
    b = R.T @ (mean - center)
    b /= np.linalg.norm(b)
    return b, center + R @ b / np.linalg.norm(b / axes)


def _chain(x, b) -> np.ndarray:
    """d(center, axes, w) / d(anchor, curvatures, axes[2], rotation about the anchor), (9, 9)."""
    _, axes, R = x
    rho = 1.0 / np.linalg.norm(b / axes)
    M = np.eye(9)
    M[3:5, 3:5] = np.diag(-axes[:2] ** 3 / (2.0 * axes[2]))   # da_i/dk_i = -a_i / (2 k_i)
    M[3:5, 5] = axes[:2] / (2.0 * axes[2])
    drho = rho ** 3 * b * b / axes ** 3 @ M[3:6, 3:6]         # d rho / d(k, a3)
    M[:3, 3:6] = -np.outer(R @ b, drho)
    M[:3, 6:] = rho * R @ np.tensordot(b, _SKEW, 1)           # c = P - rho R Rot(w) b
    return M


def _lm_step(PT, mean, x, linear, prior, mu):
    """One Levenberg–Marquardt step at fixed weights; returns (x, mu, largest move of the
    surface at the inliers [m], to first order). Measured on the surface, not the parameters:
    along the weak directions the parameters may still drift by far more without changing the
    fitted surface, and the solver would crawl after them for nothing."""
    r, J, w, scale = linear
    b, anchor = _anchor(mean, x)
    M = _chain(x, b)                                   # J stays in the body parameters
    A, g, cost = _normal_equations(r, J, w, M, _prior_rows(x[1], x[2], prior, scale))
    D = np.diag(np.diag(A))
    for _ in range(12):
        delta = np.linalg.lstsq(A + mu * D, g, rcond=1e-15)[0]
        step = _accelerated(PT, x, (b, anchor), (r, J, w, M), delta, A + mu * D)
        trial = None if step is None else _updated(x, b, anchor, step)
        gain = -1.0 if trial is None else \
            (cost - _cost(PT, trial, w, prior, scale)) / (delta @ g + mu * delta @ D @ delta)
        if gain > 0:                                   # Nielsen's damping update
            moved = float(np.abs((M @ step) @ J)[w > 0].max())
            return trial, max(mu * max(1 / 3, 1 - (2 * gain - 1) ** 3), 1e-12), moved
        mu *= 4.0
    return x, mu, 0.0                                  # no step lowers the cost: converged


def _normal_equations(r, J, w, M, prior_rows):
    """(A, g, cost) of the weighted problem with the prior rows, in the anchored parameters:
    A = M^T J W J^T M + P^T P, g = -(M^T J W r + P^T p)."""
    pr, pJ = prior_rows
    pJ = pJ @ M
    A = M.T @ _gram(J, w) @ M + pJ.T @ pJ
    return A, -(M.T @ (J @ (w * r)) + pJ.T @ pr), float(w @ (r * r) + pr @ pr)


def _gram(J, w, chunk: int = 4096) -> np.ndarray:
    """J W J^T (9, 9) summed over blocks of points: one (9, N) x (N, 9) product makes a
    multithreaded BLAS on a busy machine several times slower than this."""
    A = np.zeros((len(J), len(J)))
    for s in range(0, J.shape[1], chunk):
        Jc = J[:, s:s + chunk]
        A += (Jc * w[s:s + chunk]) @ Jc.T
    return A


def _accelerated(PT, x, anchor, linear, step, A_damped):
    """The step plus half its geodesic acceleration (Transtrum & Sethna 2012): the residuals'
    second derivative along the step, from one extra evaluation, bends it along a curved
    valley. None when the correction is too large to trust (> 0.75 of the step)."""
    r, J, w, M = linear
    h = 0.1
    probe = _updated(x, *anchor, h * step)
    if probe is None:
        return None
    r_vv = (2.0 / h) * ((residuals(PT, *probe) - r) / h - (M @ step) @ J)
    acc = np.linalg.lstsq(A_damped, -(M.T @ (J @ (w * r_vv))), rcond=1e-15)[0]
    d = np.diag(A_damped)
    if 2.0 * np.sqrt(acc * acc @ d) > 0.75 * np.sqrt(step * step @ d):
        return None
    return step + 0.5 * acc


def _updated(x, b, anchor, step):
    """(center, axes, R) after ``step`` about the anchor; None unless the curvatures and
    axes[2] stay positive."""
    _, axes, R = x
    k = axes[2] / axes[:2] ** 2 + step[3:5]
    a3 = axes[2] + step[5]
    if not ((k > 0).all() and a3 > 0):
        return None
    axes = np.append(np.sqrt(a3 / k), a3)
    R = R @ Rotation.from_rotvec(step[6:]).as_matrix()
    return anchor + step[:3] - R @ b / np.linalg.norm(b / axes), axes, R


def _cost(PT, x, w, prior, scale) -> float:
    r = residuals(PT, *x)
    pr, _ = _prior_rows(x[1], x[2], prior, scale)
    return float(w @ (r * r) + pr @ pr)
