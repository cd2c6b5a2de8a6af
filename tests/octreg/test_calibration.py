import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from octreg.calibration import AffineMap, InvalidModelError, calibration_positions, fit_affine_lm
from octreg.errors import (
    ConfigurationError,
    DegenerateFitError,
    InvalidCloudError,
    OctregError,
    TooFewPointsError,
)

VOXEL = np.array([3e-3 / 512, 3e-3 / 1024, 3e-3 / 512])      # seed 001 [m]
LOWER, UPPER = np.array([0.2e-3, 2.0e-3, 0.2e-3]), np.array([2.8e-3, 2.5e-3, 2.8e-3])


def _affine(rng):
    """A known OCT -> robot map: rotation, per-axis scale (voxel-size error) and skew."""
    R = Rotation.from_rotvec(rng.normal(scale=0.5, size=3)).as_matrix()
    A = R @ np.diag([1.02, 0.97, 1.05]) @ np.array([[1, 0.03, 0], [0, 1, -0.02], [0, 0, 1]])
    return A, rng.uniform(-20e-3, 20e-3, size=3)


def _similarity(rng):
    R = Rotation.from_rotvec(rng.normal(scale=1.0, size=3)).as_matrix()
    return 1.03 * R, rng.uniform(-20e-3, 20e-3, size=3)


def _oct_points(rng, n=9):
    return calibration_positions(n, LOWER, UPPER, rng)


@pytest.mark.parametrize("seed", range(3))
def test_affine_recovered_exactly_from_nine_points(seed):
    rng = np.random.default_rng(seed)
    A, t = _affine(rng)
    x = _oct_points(rng)
    m = fit_affine_lm(x, x @ A.T + t)
    assert m.model == "affine"
    assert np.abs(m.A - A).max() / np.abs(A).max() < 1e-9
    assert np.abs(m.t - t).max() / np.abs(t).max() < 1e-9
    assert m.rmse < 1e-12 and m.residuals.shape == (9, 3)


@pytest.mark.parametrize("seed", range(3))
def test_similarity_recovered_exactly(seed):
    rng = np.random.default_rng(10 + seed)
    A, t = _similarity(rng)
    x = _oct_points(rng)
    m = fit_affine_lm(x, x @ A.T + t, model="similarity")
    assert np.abs(m.A - A).max() / np.abs(A).max() < 1e-9
    assert np.abs(m.t - t).max() / np.abs(t).max() < 1e-9
    s = np.cbrt(np.linalg.det(m.A))
    np.testing.assert_allclose(m.A.T @ m.A, s * s * np.eye(3), atol=1e-12)


@pytest.mark.parametrize("model, truth", [("affine", _affine), ("similarity", _similarity)])
def test_lm_converges_from_a_perturbed_start(model, truth):
    rng = np.random.default_rng(3)
    A, t = truth(rng)
    x = _oct_points(rng)
    y = x @ A.T + t
    start = AffineMap(A=Rotation.from_rotvec([0.2, -0.1, 0.3]).as_matrix() @ A * 1.05,
                      t=t + 1e-3, model=model, residuals=np.zeros((9, 3)), rmse=0.0)
    m = fit_affine_lm(x, y, model=model, initial=start)
    assert np.abs(m.A - A).max() < 1e-9 and np.abs(m.t - t).max() < 1e-9 * np.abs(t).max()
    assert m.nfev > 2                                               # LM did the work


def test_affine_matches_numpy_lstsq_with_noise():
    rng = np.random.default_rng(4)
    A, t = _affine(rng)
    x = _oct_points(rng, 12)
    y = x @ A.T + t + rng.normal(scale=5e-6, size=(12, 3))
    m = fit_affine_lm(x, y)
    sol, *_ = np.linalg.lstsq(np.column_stack([x, np.ones(12)]), y, rcond=None)
    np.testing.assert_allclose(m.A, sol[:3].T, rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.t, sol[3], rtol=0, atol=1e-11)


def test_similarity_matches_kabsch_closed_form_with_noise():
    """Independent closed form: scipy's Kabsch for R, then s and t by least squares."""
    rng = np.random.default_rng(5)
    A, t = _similarity(rng)
    x = _oct_points(rng, 12)
    y = x @ A.T + t + rng.normal(scale=5e-6, size=(12, 3))
    m = fit_affine_lm(x, y, model="similarity")
    xc, yc = x - x.mean(axis=0), y - y.mean(axis=0)
    R, _ = Rotation.align_vectors(yc, xc)
    R = R.as_matrix()
    s = np.sum(yc * (xc @ R.T)) / np.sum(xc * xc)
    np.testing.assert_allclose(m.A, s * R, rtol=0, atol=1e-9)
    np.testing.assert_allclose(m.t, y.mean(axis=0) - s * R @ x.mean(axis=0), rtol=0, atol=1e-11)


@pytest.mark.parametrize("model, truth, dof", [("affine", _affine, 12),
                                               ("similarity", _similarity, 7)])
def test_noisy_residual_rmse_matches_noise_level(model, truth, dof):
    rng = np.random.default_rng(6)
    A, t = truth(rng)
    sigma, n = 10e-6, 400
    x = calibration_positions(n, LOWER, UPPER, rng)
    y = x @ A.T + t + rng.normal(scale=sigma, size=(n, 3))
    m = fit_affine_lm(x, y, model=model)
    expected = sigma * np.sqrt(3 * (n * 3 - dof) / (3 * n))     # RMS of residual norms
    assert m.rmse == pytest.approx(expected, rel=0.06)


def test_apply_inverse_round_trip():
    rng = np.random.default_rng(7)
    A, t = _affine(rng)
    x = _oct_points(rng)
    m = fit_affine_lm(x, x @ A.T + t)
    np.testing.assert_allclose(m.to_oct(m.apply(x)), x, rtol=0, atol=1e-15)
    inv = m.inverse()
    np.testing.assert_allclose(inv.A @ m.A, np.eye(3), atol=1e-12)
    assert inv.model == "affine" and inv.residuals.shape == (9, 3)


def test_calibration_positions_spread_and_reproducible():
    a = calibration_positions(9, LOWER, UPPER, np.random.default_rng(8))
    b = calibration_positions(9, LOWER, UPPER, np.random.default_rng(8))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (9, 3) and (a >= LOWER).all() and (a <= UPPER).all()
    q = (a - LOWER) / (UPPER - LOWER)
    for axis in range(3):                                     # one point per 1/9 slab
        np.testing.assert_array_equal(np.sort(np.floor(q[:, axis] * 9)), np.arange(9))
    s = np.linalg.svd(q - q.mean(axis=0), compute_uv=False) / 3.0
    assert s[-1] >= 0.15


def test_calibration_positions_errors():
    rng = np.random.default_rng(0)
    with pytest.raises(TooFewPointsError, match="n >= 4"):
        calibration_positions(3, LOWER, UPPER, rng)
    with pytest.raises(ConfigurationError, match="lower < upper"):
        calibration_positions(9, LOWER, LOWER, rng)
    with pytest.raises(ConfigurationError, match="Generator"):
        calibration_positions(9, LOWER, UPPER, 0)
    with pytest.raises(ConfigurationError, match="expected an integer"):
        calibration_positions(9.0, LOWER, UPPER, rng)
    with pytest.raises(ConfigurationError, match="min_spread"):
        calibration_positions(9, LOWER, UPPER, rng, min_spread="0.1")
    with pytest.raises(ConfigurationError, match="max_tries"):
        calibration_positions(9, LOWER, UPPER, rng, max_tries=0)
    with pytest.raises(ConfigurationError, match="corners"):
        calibration_positions(9, "a", UPPER, rng)
    with pytest.raises(DegenerateFitError, match="spread"):
        calibration_positions(4, LOWER, UPPER, rng, min_spread=0.5, max_tries=5)


def test_fit_errors():
    rng = np.random.default_rng(9)
    x = _oct_points(rng)
    y = x + 1e-3
    with pytest.raises(TooFewPointsError, match="at least 4"):
        fit_affine_lm(x[:3], y[:3])
    with pytest.raises(TooFewPointsError, match="at least 3"):
        fit_affine_lm(x[:2], y[:2], model="similarity")
    planar = x.copy()
    planar[:, 1] = 2.2e-3
    with pytest.raises(DegenerateFitError, match="coplanar"):
        fit_affine_lm(planar, y)
    with pytest.raises(DegenerateFitError, match="coplanar"):
        fit_affine_lm(x, planar)
    fit_affine_lm(planar, planar + 1e-3, model="similarity")          # planar is enough here
    line = np.outer(np.linspace(0, 1, 9), [1e-3, 2e-3, 0.5e-3])
    with pytest.raises(DegenerateFitError, match="collinear"):
        fit_affine_lm(line, y, model="similarity")
    bad = x.copy()
    bad[4, 2] = np.nan
    with pytest.raises(InvalidCloudError, match="NaN"):
        fit_affine_lm(bad, y)
    with pytest.raises(InvalidCloudError, match="robot points"):
        fit_affine_lm(x, y[:8])
    with pytest.raises(InvalidCloudError, match=r"\(N, 3\)"):
        fit_affine_lm(x[:, :2], y)
    with pytest.raises(InvalidModelError, match="similarity"):
        fit_affine_lm(x, y, model="rigid")
    assert issubclass(InvalidModelError, OctregError)
    assert issubclass(InvalidModelError, ConfigurationError)
    singular = AffineMap(A=np.diag([1.0, 1.0, 0.0]), t=np.zeros(3), model="affine",
                         residuals=np.zeros((1, 3)), rmse=0.0)
    with pytest.raises(DegenerateFitError, match="invertible"):
        singular.inverse()
