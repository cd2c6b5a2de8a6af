"""Nonrigid coherent point drift (Myronenko & Song 2010, Fig. 4), seed 000's alternative to CC.

The GMM centroids are the moving source points Y (M, 3), the data the target X (N, 3); the
deformation is Y + G W with G_ij = exp(-|y_i - y_j|^2 / (2 beta^2)). Every update is pycpd's
``DeformableRegistration`` (the same alpha, beta, w, sigma^2 start, sigma^2 update and stopping
test; a test checks the transformed points against pycpd's within 1 µm). Only the sums are
formed differently, so that seed 000's sizes run fast (docs/notes.md#cpd-speed): the E-step
over spatial tiles of the target (``_cpd_estep``; while the kernel is wide, interpolated on
Chebyshev grids, ``_cpd_chebyshev``, where the paper uses the fast Gauss transform) and the
M-step on a factor G ~= L L^T of rank k solved in k unknowns (pycpd's M x M solve is the same
equation, k = M), or a diagonal M-step when the nodes lie so far apart that G is the identity
(beta of a few µm against 300 µm nodes). Up to _DENSE_KERNEL_POINTS source points L is the
pivoted Cholesky factor of the whole G (every entry within 1e-12: pycpd's result); above them,
the paper's fast nonrigid CPD: G replaced by a rank-K approximation, K = _LOW_RANK (a Nystrom
approximation on K landmark nodes, ``_cpd_kernel``), so that memory and the M-step grow as M K
and M K^2 rather than M^2 and M k^2 with k up to M. That is exact where G has fewer significant
eigenpairs (a 2 mm kernel over seed 000's 10 mm field: ~450) and otherwise limits the
deformation to ~K smooth modes; ``NonrigidResult.kernel_residual`` bounds the kernel's error.

Outside pycpd's useful range: a target point more than ~37 sigma from every source point keeps
its weight here (pycpd's float64 kernel underflows and drops it), and an exact fit (sigma^2
rounding to <= 0) stops with sigma2 = 0 where pycpd goes on with tolerance / 10.

Seed 000 runs CPD on the OCT cloud downsampled to 300 µm (``voxel_downsample``) and moves the
dense cloud by the distance-weighted displacements of its 4 nearest downsampled points
(``transfer_displacements``).

Lateral-penalised CPD (seed 000's proposed deformation prior): alpha may be one value or one
per axis, (alpha_x, alpha_y, alpha_z) (``lateral_alpha``). The M-step's coordinates decouple,
(diag(P1) G + alpha_d sigma^2 I) W_d = (P X - diag(P1) Y)_d, so each column of W has its own
alpha_d; the prior acts through alpha_d sigma^2 against diag(P1) G, small once sigma^2 has
shrunk, so the ratio has to be large (docs/notes.md#cpd-lateral-penalty). The axes are the
clouds' frame's, so per-axis alpha is not rotation invariant; equal entries give the scalar
result bit for bit.

Units: points [m], beta [m], alpha [m^-2], tolerance on |delta sigma^2| [m^2]; alpha sigma^2
is dimensionless, so alpha scales as the inverse square of the length unit
(docs/notes.md#cpd-units).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve
from scipy.spatial import cKDTree

from . import _cpd_kernel as kernel
from ._cpd_blas import single_threaded_blas, worker_pool
from ._cpd_estep import Moments, exact_expectation, expectation, make_tiles
from .errors import ConfigurationError, DegenerateFitError, InvalidCloudError
from .validation import as_count, as_nonnegative, as_points, as_positive, as_real

_DENSE_KERNEL_POINTS = 4096  # up to this many source points G is factored whole (<= 128 MiB)
_LOW_RANK = 1024           # above them: rank of the Nystrom approximation of G (landmarks)
_RANK_SHARE = 1e-6         # M-step: columns with pivot residual < this x min(alpha) sigma^2
_GRAM_PARTS = 2            # M-step: row blocks of L^T diag(P1) L (one per E-step thread)
_kernel_is_identity = kernel.is_identity


@dataclass(frozen=True)
class CPDConfig:
    """Nonrigid CPD settings, SI; the keyword defaults of ``cpd_nonrigid``, ``voxel_downsample``
    and ``transfer_displacements`` are these fields'.

    Defaults alpha, beta: seed 000's 0.0003 µm^-2 and 2 µm, its Fig. 8 (docs/notes.md#cpd-units).
    alpha [m^-2]: a float or (3,) per axis (x, y, z of the target frame); beta [m]: kernel
    width; w: outlier weight in [0, 1); max_iterations; tolerance on |delta sigma^2| [m^2]
    (pycpd's 0.001 in mm^2); spacing [m]: voxel downsampling of the aligned OCT cloud (seed
    000: 300 µm); neighbours: the dense transfer's k (seed 000: 4).
    """

    alpha: float | tuple[float, float, float] = 3e8
    beta: float = 2e-6
    w: float = 0.0
    max_iterations: int = 100
    tolerance: float = 1e-9
    spacing: float = 300e-6
    neighbours: int = 4

    def __post_init__(self):
        _alpha_vector(self.alpha)
        _check_parameters(self.beta, self.max_iterations, self.tolerance, self.w)
        as_positive(self.spacing, "spacing", "a positive voxel edge [m]")
        as_count(self.neighbours, "neighbours")


_D = CPDConfig                  # its field defaults are the functions' below


@dataclass(frozen=True)
class NonrigidResult:
    """Outcome of ``cpd_nonrigid``.

    transformed: (M, 3) Y + G W [m]; displacement: (M, 3) G W [m]; iterations: EM iterations;
    sigma2: final GMM variance [m^2]; converged: sigma^2 = 0 (an exact fit), or
    |delta sigma^2| <= tolerance before max_iterations with sigma^2 below the target's
    per-coordinate variance
    (a mixture as wide as the target has resolved no correspondence: far-apart clouds stall
    the EM with delta sigma^2 ~ 0, which is not a registration); kernel_rank: columns k of the
    factor of G; pair_fraction: share of the M x N source-target pairs evaluated one by one,
    mean over the iterations (the interpolated iterations of wide kernels evaluate none);
    kernel_residual: bound of every entry of G - L L^T (<= 1e-12 up to _DENSE_KERNEL_POINTS
    source points; above them the low-rank kernel's error, module docstring).
    """

    transformed: np.ndarray
    displacement: np.ndarray
    iterations: int
    sigma2: float
    converged: bool
    kernel_rank: int
    pair_fraction: float
    kernel_residual: float = 0.0


def cpd_nonrigid(src, tgt, alpha: float | Sequence[float], beta: float,
                 max_iterations: int = _D.max_iterations, tolerance: float = _D.tolerance,
                 w: float = _D.w) -> NonrigidResult:
    """Deform (M, 3) ``src`` onto (N, 3) ``tgt`` [m] by nonrigid CPD (Fig. 4 of the paper).

    alpha [m^-2]: regularisation weight (lambda of the paper, pycpd's alpha), a positive float
    or a (3,) sequence (alpha_x, alpha_y, alpha_z) weighting each coordinate of the
    displacement separately (module docstring; ``lateral_alpha``); beta [m]: width of the
    coherence kernel G; w in [0, 1): weight of the uniform outlier component; stops after
    max_iterations or when |delta sigma^2| <= tolerance [m^2] (pycpd's test; its default 0.001
    for coordinates in mm is the 1e-9 m^2 here).
    """
    Y = as_points(src, "cpd source")
    X = as_points(tgt, "cpd target")
    alpha = _alpha_vector(alpha)
    _check_parameters(beta, max_iterations, tolerance, w)
    origin = X.mean(axis=0)          # CPD is translation invariant; centring helps float32
    Y, X = Y - origin, X - origin
    sigma2 = _initial_sigma2(X, Y)
    with single_threaded_blas(), worker_pool() as pool:
        L, pivots = (None, None) if _kernel_is_identity(Y, float(beta)) else \
            _kernel_factor(Y, float(beta))
        tiles = make_tiles(X)
        V = np.zeros_like(Y)
        iterations, diff, pairs = 0, np.inf, 0
        while iterations < max_iterations and diff > tolerance:
            with np.errstate(over="ignore", invalid="ignore"):     # checked on the next line
                mom = expectation(Y + V, tiles, sigma2, float(w), len(X), pool)
            if not _finite_moments(mom):                 # float32 exponents overflowed
                mom = exact_expectation(Y + V, X, sigma2, float(w))
            # M-step (pycpd): B = P X - diag(P1) Y = s1 + diag(P1) (T - Y), T = Y + V
            B = mom.s1 + mom.p1[:, None] * V
            V_new = _deformation(L, pivots, mom.p1, B, alpha * sigma2, pool)
            new_sigma2 = _updated_sigma2(mom, V_new - V)
            diff, sigma2, V = abs(new_sigma2 - sigma2), max(new_sigma2, 0.0), V_new
            iterations, pairs = iterations + 1, pairs + mom.pairs
            if sigma2 == 0.0:
                break
    converged = sigma2 == 0.0 or (diff <= tolerance and sigma2 < _spread(X))
    return NonrigidResult(transformed=Y + V + origin, displacement=V, iterations=iterations,
                          sigma2=sigma2, converged=bool(converged),
                          kernel_rank=len(Y) if L is None else L.shape[1],
                          pair_fraction=pairs / (iterations * len(X) * len(Y)),
                          kernel_residual=0.0 if L is None else kernel.residual(L))


def lateral_alpha(alpha_z: float, ratio: float) -> tuple[float, float, float]:
    """(alpha_x, alpha_y, alpha_z) = (ratio alpha_z, ratio alpha_z, alpha_z) [m^-2] for
    ``cpd_nonrigid``: lateral displacement penalised ``ratio`` times more than displacement
    along z (ratio > 1 favours depth; module docstring for how large it has to be)."""
    alpha_z, ratio = as_positive(alpha_z, "alpha_z"), as_positive(ratio, "ratio")
    lateral = ratio * alpha_z
    return (lateral, lateral, alpha_z)


def _alpha_vector(alpha) -> np.ndarray:
    """(3,) per-axis alpha [m^-2] from a positive real or a (3,) sequence of them."""
    try:
        values = np.asarray(alpha)
    except ValueError:                               # ragged nesting
        values = np.empty(0, dtype=object)
    if values.ndim == 0:
        return np.full(3, as_positive(alpha, "alpha", "a positive finite real number [m^-2] "
                                                      "(or three, one per axis)"))
    if values.shape != (3,) or values.dtype.kind not in "iuf":
        raise ConfigurationError(f"alpha: expected a real or a (3,) sequence of reals (alpha_x, "
                          f"alpha_y, alpha_z) [m^-2], got {alpha!r}")
    if not (np.all(np.isfinite(values)) and np.all(values > 0)):
        raise ConfigurationError(f"alpha: expected positive finite values (alpha_x, alpha_y, "
                          f"alpha_z) [m^-2], got {values.tolist()}")
    return values.astype(float)


def _check_parameters(beta, max_iterations, tolerance, w) -> None:
    as_positive(beta, "beta", "a positive finite value [m]")
    as_count(max_iterations, "max_iterations")
    as_nonnegative(tolerance, "tolerance", "a finite value >= 0 [m^2]")
    if not 0.0 <= as_real(w, "w", "an outlier weight in [0, 1)") < 1.0:
        raise ConfigurationError(f"w: expected an outlier weight in [0, 1), got {w}")


def _initial_sigma2(X: np.ndarray, Y: np.ndarray) -> float:
    """sum_mn |x_n - y_m|^2 / (D M N) (pycpd, paper Fig. 4), in closed form about the means."""
    mx, my = X.mean(axis=0), Y.mean(axis=0)
    sigma2 = (np.sum((mx - my) ** 2) + np.mean(np.sum((X - mx) ** 2, axis=1))
              + np.mean(np.sum((Y - my) ** 2, axis=1))) / 3.0
    if not sigma2 > 0:
        raise DegenerateFitError("cpd: expected clouds with some spread, got every source and "
                                 "target point at one position (sigma^2 = 0)")
    return float(sigma2)


def _finite_moments(mom: Moments) -> bool:
    return bool(np.isfinite(mom.p1).all() and np.isfinite(mom.s1).all()
                and np.isfinite(mom.s2).all())


def _spread(X: np.ndarray) -> float:
    """Per-coordinate variance of the (N, 3) target about its mean [m^2]: the GMM variance
    sigma^2 must fall below it for CPD to have resolved any correspondence."""
    return float(np.mean(np.sum((X - X.mean(axis=0)) ** 2, axis=1)) / 3.0)


def _kernel_factor(Y: np.ndarray, beta: float) -> tuple[np.ndarray, np.ndarray]:
    """(M, k) L with G ~= L L^T and the (k,) decreasing pivot residuals (``_deformation``):
    the whole G by pivoted Cholesky up to _DENSE_KERNEL_POINTS source points, above them its
    Nystrom approximation on _LOW_RANK landmarks (``_cpd_kernel``: O(M K) memory and
    time)."""
    if len(Y) <= _DENSE_KERNEL_POINTS:
        return kernel.factor_dense(Y, beta)
    return kernel.factor_low_rank(Y, beta, _LOW_RANK)


def _deformation(L: np.ndarray | None, pivots: np.ndarray | None, p1: np.ndarray,
                 B: np.ndarray, mu: np.ndarray, pool=None) -> np.ndarray:
    """(M, 3) G W of the M-step (diag(P1) G + mu_d I) W_d = B_d per coordinate d,
    B = P X - diag(P1) Y, mu = alpha sigma^2 (3,) (pycpd's form of eq. (22) of arXiv:0905.2635;
    the columns decouple). With G = L L^T and z = L^T W_d: W_d = (B_d - diag(P1) L z) / mu_d,
    so (mu_d I + L^T diag(P1) L) z = L^T B_d and G W_d = L z. Columns of L whose pivot residual
    is below _RANK_SHARE min(mu) change G W by < ~1 nm and are left out; coordinates with equal
    mu share one factorisation; L^T diag(P1) L is formed in _GRAM_PARTS row blocks, on
    ``pool``'s threads when given (``_gram``). L None: G = I (``_kernel_is_identity``), so
    W_d = B_d / (P1 + mu_d)."""
    if L is None:
        return B / (p1[:, None] + mu)
    L = L[:, :max(1, int(np.sum(pivots > _RANK_SHARE * mu.min())))]
    A = _gram(L * np.sqrt(p1)[:, None], pool)       # L^T diag(P1) L, shared by the axes
    GW, values = np.empty_like(B), np.unique(mu)
    for i, m in enumerate(values):
        axes = np.flatnonzero(mu == m)
        Am = A if i == len(values) - 1 else A.copy()    # the last solve may consume A
        Am[np.diag_indices_from(Am)] += m
        factor = _cholesky(Am, m)
        GW[:, axes] = L @ cho_solve(factor, L.T @ B[:, axes], check_finite=False)
    return GW


def _gram(Ls: np.ndarray, pool=None) -> np.ndarray:
    """(k, k) Ls^T Ls of the (M, k) Ls as the sum over _GRAM_PARTS fixed blocks of rows, each
    product on one of ``pool``'s threads when given (BLAS is held to one thread there): the
    same sum, bit for bit, with or without the pool."""
    rows = [slice(part[0], part[-1] + 1) for part in
            np.array_split(np.arange(len(Ls)), min(_GRAM_PARTS, len(Ls)))]
    parts = list((pool.map if pool is not None else map)(lambda r: Ls[r].T @ Ls[r], rows))
    return sum(parts[1:], parts[0])


def _cholesky(A: np.ndarray, mu: float):
    """cho_factor of the M-step matrix mu I + L^T diag(P1) L (positive definite in exact
    arithmetic); DegenerateFitError when rounding leaves it indefinite (mu vanishing beside
    the entries of L^T diag(P1) L)."""
    try:
        return cho_factor(A, overwrite_a=True, check_finite=False)
    except np.linalg.LinAlgError:
        raise DegenerateFitError(
            f"cpd: expected a positive definite M-step, got a singular one at alpha sigma^2 = "
            f"{mu:.3g} (alpha too small for these clouds, or coincident source points)") from None


def _updated_sigma2(mom: Moments, step: np.ndarray) -> float:
    """sum_mn P_mn |x_n - t'_m|^2 / (N_P D) at the new positions t' = t + step (Fig. 4), from
    the E-step sums about t: s2 - 2 step . s1 + p1 |step|^2 per source point."""
    total = mom.s2 - 2 * np.sum(step * mom.s1, axis=1) + mom.p1 * np.sum(step ** 2, axis=1)
    return float(np.sum(total) / (np.sum(mom.p1) * 3.0))


def transfer_displacements(dense, sparse, displacement,
                           k: int = _D.neighbours) -> np.ndarray:
    """Move (K, 3) ``dense`` [m] by the inverse-distance-weighted (M, 3) ``displacement`` of its
    k nearest (M, 3) ``sparse`` points (seed 000: k = 4, k-d tree), ``sparse`` being the
    downsampled cloud before the deformation (``cpd_nonrigid``'s src); a dense point on a sparse
    point takes that point's displacement. Returns the moved (K, 3) cloud [m]."""
    P = as_points(dense, "dense points")
    S = as_points(sparse, "sparse points")
    U = as_points(displacement, "displacement")
    if len(U) != len(S):
        raise InvalidCloudError(f"displacement: expected one row per sparse point ({len(S)}), "
                                f"got {len(U)}")
    k = as_count(k, "k (at most the sparse points)", 1, len(S))
    d, idx = cKDTree(S).query(P, k=k)
    d, idx = d.reshape(len(P), -1), idx.reshape(len(P), -1)
    exact = d == 0
    with np.errstate(divide="ignore"):
        weight = np.where(exact.any(axis=1, keepdims=True), exact, 1.0 / d)
    weight /= weight.sum(axis=1, keepdims=True)
    return P + np.einsum("ij,ijk->ik", weight, U[idx])


def voxel_downsample(points, spacing: float = _D.spacing) -> np.ndarray:
    """Centroids of the points in each cubic voxel of edge ``spacing`` [m] (grid anchored at the
    cloud's minimum corner), ordered by voxel index: (V, 3) [m]."""
    P = as_points(points, "points")
    spacing = as_positive(spacing, "spacing", "a positive voxel edge [m]")
    keys = np.floor((P - P.min(axis=0)) / spacing).astype(np.int64)
    _, inverse, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, inverse.ravel(), P)
    return sums / counts[:, None]
