"""Nonrigid coherent point drift (Myronenko & Song 2010, Fig. 4), seed 000's alternative to CC.

The GMM centroids are the moving source points Y (M, 3), the data the target X (N, 3); the
deformation is Y + G W with G_ij = exp(-|y_i - y_j|^2 / (2 beta^2)). Every update is pycpd's
``DeformableRegistration`` (the same alpha, beta, w, sigma^2 start, sigma^2 update and stopping
test; a test checks the transformed points against pycpd's within 1 µm). What differs is how
the sums are formed, so that seed 000's sizes (~1 200 x 40 000) take a fraction of a second
where pycpd takes a minute: the E-step over spatial tiles of the target (``_cpd_estep``) and
the M-step on a pivoted-Cholesky factor G ~= L L^T of rank k (residual diagonal below
``_KERNEL_TOLERANCE``), solved in k unknowns (pycpd's M x M solve is the same equation, k = M).

Differences from pycpd outside its useful range: a target point more than ~37 sigma from every
source point keeps its weight here (pycpd's float64 kernel underflows and drops it), and an
exact fit (sigma^2 rounding to <= 0) stops with sigma2 = 0 where pycpd goes on with
tolerance / 10.

Seed 000 runs CPD on the OCT cloud downsampled to 300 µm (``voxel_downsample``) and moves the
dense cloud by the distance-weighted displacements of its 4 nearest downsampled points
(``transfer_displacements``).

Units: points [m], beta [m], alpha [m^-2] (alpha sigma^2 is dimensionless, so alpha scales as
the inverse square of the length unit: pycpd's alpha for coordinates in mm is 1e6 x smaller
than here), tolerance on |delta sigma^2| [m^2].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

from ._cpd_estep import Moments, expectation, make_tiles, single_threaded_blas
from .errors import DegenerateFitError, OctregError
from .validation import as_points

_KERNEL_TOLERANCE = 1e-12  # residual diagonal of the pivoted Cholesky factor of G
_RANK_SHARE = 1e-6         # M-step: columns with pivot residual < this x alpha sigma^2 dropped


@dataclass(frozen=True)
class NonrigidResult:
    """Outcome of ``cpd_nonrigid``.

    transformed: (M, 3) Y + G W [m]; displacement: (M, 3) G W [m]; iterations: EM iterations;
    sigma2: final GMM variance [m^2]; converged: |delta sigma^2| <= tolerance before
    max_iterations; kernel_rank: columns k of the factor of G; pair_fraction: share of the
    M x N source-target pairs evaluated, mean over the iterations.
    """

    transformed: np.ndarray
    displacement: np.ndarray
    iterations: int
    sigma2: float
    converged: bool
    kernel_rank: int
    pair_fraction: float


def cpd_nonrigid(src, tgt, alpha: float, beta: float, max_iterations: int = 100,
                 tolerance: float = 1e-9, w: float = 0.0) -> NonrigidResult:
    """Deform (M, 3) ``src`` onto (N, 3) ``tgt`` [m] by nonrigid CPD (Fig. 4 of the paper).

    alpha [m^-2]: regularisation weight (lambda of the paper, pycpd's alpha); beta [m]: width of
    the coherence kernel G; w in [0, 1): weight of the uniform outlier component; stops after
    max_iterations or when |delta sigma^2| <= tolerance [m^2] (pycpd's test; its default 0.001
    for coordinates in mm is the 1e-9 m^2 here).
    """
    Y = as_points(src, "cpd source")
    X = as_points(tgt, "cpd target")
    _check_parameters(alpha, beta, max_iterations, tolerance, w)
    origin = X.mean(axis=0)          # CPD is translation invariant; centring helps float32
    Y, X = Y - origin, X - origin
    sigma2 = _initial_sigma2(X, Y)
    with single_threaded_blas():
        L, pivots = _kernel_factor(Y, float(beta))
        tiles = make_tiles(X)
        V = np.zeros_like(Y)
        iterations, diff, pairs = 0, np.inf, 0
        while iterations < max_iterations and diff > tolerance:
            mom = expectation(Y + V, tiles, sigma2, float(w), len(X))
            # M-step (pycpd): B = P X - diag(P1) Y = s1 + diag(P1) (T - Y), T = Y + V
            B = mom.s1 + mom.p1[:, None] * V
            V_new = _deformation(L, pivots, mom.p1, B, alpha * sigma2)
            new_sigma2 = _updated_sigma2(mom, V_new - V)
            diff, sigma2, V = abs(new_sigma2 - sigma2), max(new_sigma2, 0.0), V_new
            iterations, pairs = iterations + 1, pairs + mom.pairs
            if sigma2 == 0.0:
                break
    return NonrigidResult(transformed=Y + V + origin, displacement=V, iterations=iterations,
                          sigma2=sigma2, converged=bool(diff <= tolerance or sigma2 == 0.0),
                          kernel_rank=L.shape[1],
                          pair_fraction=pairs / (iterations * len(X) * len(Y)))


def _real(value, name: str) -> float:
    """``value`` as a float, or OctregError if it is not a real number (bools excluded)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise OctregError(f"{name}: expected a real number, got {value!r}")
    return float(value)


def _is_integer(value) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _check_parameters(alpha, beta, max_iterations, tolerance, w) -> None:
    for name, value, unit in (("alpha", alpha, "m^-2"), ("beta", beta, "m")):
        if not (np.isfinite(_real(value, name)) and value > 0):
            raise OctregError(f"{name}: expected a positive finite value [{unit}], got {value}")
    if not _is_integer(max_iterations) or max_iterations < 1:
        raise OctregError(f"max_iterations: expected an integer >= 1, got {max_iterations!r}")
    if not (np.isfinite(_real(tolerance, "tolerance")) and tolerance >= 0):
        raise OctregError(f"tolerance: expected a finite value >= 0 [m^2], got {tolerance}")
    if not (np.isfinite(_real(w, "w")) and 0.0 <= w < 1.0):
        raise OctregError(f"w: expected an outlier weight in [0, 1), got {w}")


def _initial_sigma2(X: np.ndarray, Y: np.ndarray) -> float:
    """sum_mn |x_n - y_m|^2 / (D M N) (pycpd, paper Fig. 4), in closed form about the means."""
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    sigma2 = (np.sum((mx - my) ** 2) + np.mean(np.sum((X - mx) ** 2, axis=1))
              + np.mean(np.sum((Y - my) ** 2, axis=1))) / 3.0
    if not sigma2 > 0:
        raise DegenerateFitError("cpd: expected clouds with some spread, got every source and "
                                 "target point at one position (sigma^2 = 0)")
    return float(sigma2)


def _kernel_factor(Y: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, k) L with G ~= L L^T by pivoted Cholesky, and the (k,) residual diagonal at each
    pivot (decreasing: a bound of every entry of G - L_j L_j^T for the first j columns); stops
    below _KERNEL_TOLERANCE. Columns of G are computed as they are needed."""
    M = len(Y)
    R, pivots = np.empty((min(M, 64), M)), []        # rows of L^T, grown by doubling
    residual = np.ones(M)
    for k in range(M):
        p = int(np.argmax(residual))
        if residual[p] <= _KERNEL_TOLERANCE:
            break
        if k == len(R):
            R = np.concatenate([R, np.empty((min(k, M - k), M))])
        g = np.exp(-np.sum((Y - Y[p]) ** 2, axis=1) / (2 * beta ** 2))
        R[k] = (g - R[:k, p] @ R[:k]) / np.sqrt(residual[p])
        pivots.append(residual[p])
        residual -= R[k] ** 2
        residual[p] = 0.0
    return R[:len(pivots)].T.copy(), np.array(pivots)


def _deformation(L: np.ndarray, pivots: np.ndarray, p1: np.ndarray, B: np.ndarray,
                 mu: float) -> np.ndarray:
    """G W of the M-step (diag(P1) G + mu I) W = B, B = P X - diag(P1) Y, mu = alpha sigma^2
    (pycpd's form of eq. (22) of arXiv:0905.2635). With G = L L^T and z = L^T W:
    W = (B - diag(P1) L z) / mu, so (mu I + L^T diag(P1) L) z = L^T B and G W = L z. Columns
    whose pivot residual is below _RANK_SHARE mu change G W by < ~1 nm and are left out."""
    L = L[:, :max(1, int(np.sum(pivots > _RANK_SHARE * mu)))]
    Ls = L * np.sqrt(p1)[:, None]
    A = Ls.T @ Ls
    A[np.diag_indices_from(A)] += mu
    return L @ cho_solve(cho_factor(A, check_finite=False), L.T @ B, check_finite=False)


def _updated_sigma2(mom: Moments, step: np.ndarray) -> float:
    """sum_mn P_mn |x_n - t'_m|^2 / (N_P D) at the new positions t' = t + step (Fig. 4), from
    the E-step sums about t: s2 - 2 step . s1 + p1 |step|^2 per source point."""
    total = mom.s2 - 2 * np.sum(step * mom.s1, axis=1) + mom.p1 * np.sum(step ** 2, axis=1)
    return float(np.sum(total) / (np.sum(mom.p1) * 3.0))


def transfer_displacements(dense, sparse, displacement, k: int = 4) -> np.ndarray:
    """Move (K, 3) ``dense`` [m] by the inverse-distance-weighted (M, 3) ``displacement`` of its
    k nearest (M, 3) ``sparse`` points (seed 000: k = 4, k-d tree), ``sparse`` being the
    downsampled cloud before the deformation (``cpd_nonrigid``'s src); a dense point on a sparse
    point takes that point's displacement. Returns the moved (K, 3) cloud [m]."""
    P = as_points(dense, "dense points")
    S = as_points(sparse, "sparse points")
    U = as_points(displacement, "displacement")
    if len(U) != len(S):
        raise OctregError(f"displacement: expected one row per sparse point ({len(S)}), "
                          f"got {len(U)}")
    if not _is_integer(k) or not 1 <= k <= len(S):
        raise OctregError(f"k: expected an integer in [1, {len(S)}] (the sparse points), "
                          f"got {k!r}")
    d, idx = cKDTree(S).query(P, k=int(k))
    d, idx = d.reshape(len(P), -1), idx.reshape(len(P), -1)
    exact = d == 0
    with np.errstate(divide="ignore"):
        weight = np.where(exact.any(axis=1, keepdims=True), exact, 1.0 / d)
    weight /= weight.sum(axis=1, keepdims=True)
    return P + np.einsum("ij,ijk->ik", weight, U[idx])


def voxel_downsample(points, spacing: float = 300e-6) -> np.ndarray:
    """Centroids of the points in each cubic voxel of edge ``spacing`` [m] (grid anchored at the
    cloud's minimum corner), ordered by voxel index: (V, 3) [m]."""
    P = as_points(points, "points")
    if not (np.isfinite(_real(spacing, "spacing")) and spacing > 0):
        raise OctregError(f"spacing: expected a positive voxel edge [m], got {spacing}")
    keys = np.floor((P - P.min(axis=0)) / spacing).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), P)
    return sums / counts[:, None]
