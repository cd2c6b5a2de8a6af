"""octreg.cpd with one alpha per axis (lateral-penalised CPD): the scalar case unchanged, a
depth-only case, the M-step and a small registration against dense per-axis references,
``lateral_alpha`` and the alpha error paths."""

import numpy as np
import pytest
from analytic import cap, grid_xy

from octreg.cpd import _deformation, _kernel_factor, cpd_nonrigid, lateral_alpha
from octreg.errors import OctregError

R_TARGET, R_SOURCE = 9.4e-3, 20e-3    # a steep bowl (model eye) and a flat one (OCT before CC)


def _bowl(radius: float, xy: np.ndarray) -> np.ndarray:
    """Lower spherical cap of ``radius`` over xy [m], lowest point at the origin."""
    return cap(radius, xy, center=(0.0, 0.0, radius))


@pytest.fixture(scope="module")
def bowls():
    """(source, target): a flat bowl at 400 µm and a noisy steep one at 200 µm, 4 x 4 mm."""
    rng = np.random.default_rng(5)
    tgt = _bowl(R_TARGET, grid_xy(2e-3, 21)) + rng.normal(scale=10e-6, size=(441, 3))
    src = _bowl(R_SOURCE, grid_xy(2e-3, 11)) + [50e-6, -30e-6, 20e-6]
    return src, tgt


def _dense_cpd(Y, X, alpha, beta, max_iterations=100, tolerance=1e-9):
    """pycpd's DeformableRegistration (w = 0) with full float64 matrices and the M-step
    (diag(P1) G + alpha_d sigma^2 I) W_d = (P X - diag(P1) Y)_d solved per coordinate d."""
    alpha = np.broadcast_to(np.asarray(alpha, dtype=float), (3,))
    G = np.exp(-np.sum((Y[:, None] - Y[None]) ** 2, axis=2) / (2 * beta ** 2))
    sigma2 = np.sum((X[None] - Y[:, None]) ** 2) / (3 * len(Y) * len(X))
    T, diff, iterations = Y.copy(), np.inf, 0
    while iterations < max_iterations and diff > tolerance:
        P = np.exp(-np.sum((X[None] - T[:, None]) ** 2, axis=2) / (2 * sigma2))
        P /= P.sum(axis=0)
        p1, px = P.sum(axis=1), P @ X
        W = np.column_stack([np.linalg.solve(p1[:, None] * G + a * sigma2 * np.eye(len(Y)),
                                             px[:, d] - p1 * Y[:, d])
                             for d, a in enumerate(alpha)])
        T = Y + G @ W
        new = (P.sum(axis=0) @ np.sum(X * X, axis=1) - 2 * np.sum(T * px)
               + p1 @ np.sum(T * T, axis=1)) / (3 * p1.sum())
        diff, sigma2, iterations = abs(new - sigma2), new, iterations + 1
    return T, iterations


@pytest.mark.parametrize("vector", [[300.0] * 3, (300, 300, 300), np.full(3, 300.0)])
def test_equal_per_axis_alphas_give_the_scalar_result_bit_for_bit(bowls, vector):
    src, tgt = bowls
    a, b = cpd_nonrigid(src, tgt, 300.0, 2e-3), cpd_nonrigid(src, tgt, vector, 2e-3)
    assert np.array_equal(a.transformed, b.transformed)
    assert (a.sigma2, a.iterations) == (b.sigma2, b.iterations)


def test_huge_lateral_alpha_deforms_along_z_only():
    """Flat bowl onto the steep one: the vertical gap is closed by z alone when lateral motion
    is penalised; isotropic CPD also slides the points sideways by ~0.1 mm."""
    xy = grid_xy(2e-3, 15)
    src, tgt = _bowl(R_SOURCE, xy), _bowl(R_TARGET, grid_xy(2e-3, 41))
    gap = _bowl(R_TARGET, xy)[:, 2] - src[:, 2]                    # up to 0.23 mm
    isotropic = cpd_nonrigid(src, tgt, 300.0, 2e-3).displacement
    lateral = cpd_nonrigid(src, tgt, lateral_alpha(300.0, 1e12), 2e-3).displacement
    dz = np.abs(lateral[:, 2]).max()
    assert np.abs(isotropic[:, :2]).max() > 0.1 * np.abs(isotropic[:, 2]).max()
    assert dz > 0.8 * gap.max()
    assert np.abs(lateral[:, :2]).max() < 1e-4 * dz
    inner = np.abs(xy).max(axis=1) < 1.5e-3                         # away from the rim
    assert np.abs(lateral[inner, 2] - gap[inner]).max() < 5e-6


@pytest.mark.parametrize("alpha", [(300.0, 300.0, 300.0), (3e6, 3e6, 300.0),
                                   (300.0, 5e4, 2e6), (1e14, 1e14, 50.0)])
@pytest.mark.parametrize("sigma2", [1e-6, 1e-8])
def test_per_axis_m_step_matches_a_dense_solve(alpha, sigma2):
    """G W_d from the low-rank factor against G (diag(P1) G + mu_d I)^-1 B_d, G dense."""
    rng = np.random.default_rng(3)
    Y = _bowl(R_SOURCE, grid_xy(2e-3, 14))
    Y -= Y.mean(axis=0)
    G = np.exp(-np.sum((Y[:, None] - Y[None]) ** 2, axis=2) / (2 * (2e-3) ** 2))
    u = Y[:, :2] / 2e-3                     # a smooth 0.1 mm displacement field, weights P1
    field = 100e-6 * np.column_stack([np.sin(u[:, 0] + u[:, 1]), np.cos(2 * u[:, 0]) * u[:, 1],
                                      u[:, 0] ** 2 - u[:, 1] ** 2])
    p1 = rng.uniform(0.2, 5.0, len(Y))
    B, mu = p1[:, None] * field, np.array(alpha) * sigma2
    expected = np.column_stack([G @ np.linalg.solve(p1[:, None] * G + m * np.eye(len(Y)),
                                                    B[:, d]) for d, m in enumerate(mu)])
    L, pivots = _kernel_factor(Y, 2e-3)
    assert np.abs(_deformation(L, pivots, p1, B, mu) - expected).max() < 1e-9


@pytest.mark.parametrize("alpha", [300.0, (3e6, 3e6, 300.0), (300.0, 5e4, 2e6)])
def test_per_axis_registration_matches_the_dense_reference(bowls, alpha):
    src, tgt = bowls
    expected, iterations = _dense_cpd(src, tgt, alpha, 2e-3)
    result = cpd_nonrigid(src, tgt, alpha, 2e-3)
    assert result.iterations == iterations
    assert np.abs(result.transformed - expected).max() < 1e-8


def test_lateral_alpha_scales_x_and_y():
    assert lateral_alpha(300.0, 1e4) == (3e6, 3e6, 300.0)
    assert lateral_alpha(50, 1) == (50.0, 50.0, 50.0)


@pytest.mark.parametrize("alpha_z, ratio", [(0.0, 10.0), (300.0, -1.0), (np.nan, 10.0),
                                            (300.0, np.inf), ("300", 10.0)])
def test_lateral_alpha_rejects_bad_input(alpha_z, ratio):
    with pytest.raises(OctregError, match="expected"):
        lateral_alpha(alpha_z, ratio)


@pytest.mark.parametrize("alpha, message", [
    ([300.0, 300.0], r"\(3,\) sequence"), ([[300.0] * 3], r"\(3,\) sequence"),
    (np.ones(4), r"\(3,\) sequence"), ([300.0, [1.0, 2.0]], r"\(3,\) sequence"),
    (["a", "b", "c"], r"\(3,\) sequence"), ([True, True, True], r"\(3,\) sequence"),
    ([300.0, -1.0, 300.0], "positive finite"), ([300.0, np.nan, 300.0], "positive finite"),
    ([0.0, 1.0, 1.0], "positive finite"), ([np.inf, 1.0, 1.0], "positive finite"),
    (-300.0, "positive finite"), (np.nan, "positive finite"), (None, "real number"),
])
def test_cpd_rejects_bad_alpha(bowls, alpha, message):
    src, tgt = bowls
    with pytest.raises(OctregError, match=f"alpha: expected .*{message}.*got"):
        cpd_nonrigid(src, tgt, alpha, 2e-3)
