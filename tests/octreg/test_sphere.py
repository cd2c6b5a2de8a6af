import numpy as np
import pytest
from analytic import cap, gaussian_pit, grid_xy
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import least_squares

from octreg import (
    ConfigurationError,
    DegenerateFitError,
    InvalidCloudError,
    Sphere,
    TooFewPointsError,
    fit_sphere,
)
from sim.eye import model_eye

R_MODEL = 9.356e-3
CENTER = np.array([1.0e-3, -2.0e-3, 5.0e-3])


def test_exact_cap_recovered_to_0p1_um():
    p = cap(R_MODEL, grid_xy(5e-3, 101), CENTER)          # 10 x 10 mm cap
    s = fit_sphere(p)
    assert abs(s.radius - R_MODEL) < 0.1e-6
    assert np.linalg.norm(s.center - CENTER) < 0.1e-6
    assert s.rms < 1e-9 and s.inlier_fraction == 1.0


def test_noisy_cap_radius_within_5_um():
    rng = np.random.default_rng(0)
    p = cap(R_MODEL, grid_xy(5e-3, 200), CENTER)           # 40 000 points
    u = (p - CENTER) / R_MODEL
    p += rng.normal(scale=12.5e-6, size=(len(p), 1)) * u
    s = fit_sphere(p)
    assert abs(s.radius - R_MODEL) < 5e-6
    assert abs(s.rms - 12.5e-6) < 1e-6


def test_plain_fit_matches_scipy_least_squares():
    """Independent implementation of eq. 2: scipy's trust-region least squares."""
    rng = np.random.default_rng(1)
    p = cap(R_MODEL, grid_xy(5e-3, 60), CENTER) + rng.normal(scale=20e-6, size=(3600, 3))
    ours = fit_sphere(p, robust=False)
    ref = least_squares(lambda x: np.linalg.norm(p - x[:3], axis=1) - x[3],
                        np.append(CENTER + 1e-4, 1.1 * R_MODEL), method="trf",
                        xtol=1e-15, ftol=1e-15, gtol=1e-15).x
    assert abs(ours.radius - ref[3]) < 1e-9
    assert np.linalg.norm(ours.center - ref[:3]) < 1e-9


def test_features_do_not_bias_the_robust_fit():
    """A phantom-like retina (pit, ONH cup and rim, vessels, wires) on a 9.356 mm sphere."""
    eye = model_eye()
    p = eye.surface(grid_xy(5e-3, 200))
    robust, plain = fit_sphere(p), fit_sphere(p, robust=False)
    assert abs(robust.radius - eye.radius) < 1e-6
    assert np.linalg.norm(robust.center) < 1e-6
    assert abs(plain.radius - eye.radius) > 10e-6           # eq. 2 as printed is pulled
    assert robust.inlier_fraction < 1.0


@settings(max_examples=25, deadline=None)
@given(radius=st.floats(5e-3, 40e-3), half=st.floats(1e-3, 4e-3),
       cx=st.floats(-0.1, 0.1), cy=st.floats(-0.1, 0.1), cz=st.floats(-0.1, 0.1))
def test_any_exact_cap_is_recovered(radius, half, cx, cy, cz):
    half = min(half, 0.6 * radius)                        # the square's corners stay on the cap
    c = np.array([cx, cy, cz])
    s = fit_sphere(cap(radius, grid_xy(half, 30), c))
    assert abs(s.radius - radius) < 1e-9 * radius / 1e-3
    assert np.linalg.norm(s.center - c) < 1e-9 * radius / 1e-3


def test_pit_residual_is_positive_outside():
    p = cap(R_MODEL, grid_xy(5e-3, 101), CENTER, depth=gaussian_pit(150e-6, 0.45e-3))
    s = fit_sphere(p)
    bottom = p[np.argmin(np.sum((p[:, :2] - CENTER[:2]) ** 2, axis=1))]
    assert s.residuals(bottom[None])[0] == pytest.approx(150e-6, abs=1e-6)


@pytest.mark.parametrize("points, error", [
    (np.zeros((0, 3)), TooFewPointsError),
    (np.zeros((3, 3)) + np.arange(3)[:, None], TooFewPointsError),
    (np.zeros((10, 2)), InvalidCloudError),
    (np.full((10, 3), np.nan), InvalidCloudError),
    (np.outer(np.linspace(0, 1e-3, 20), [1.0, 2.0, 3.0]), DegenerateFitError),     # collinear
    (np.column_stack([grid_xy(5e-3, 10), np.zeros(100)]), DegenerateFitError),      # plane
])
def test_bad_input_raises(points, error):
    with pytest.raises(error) as info:
        fit_sphere(points)
    assert "expected" in str(info.value)


def test_nearly_planar_points_are_degenerate():
    p = np.column_stack([grid_xy(5e-3, 10), 1e-12 * np.arange(100) % 3e-12])
    with pytest.raises(DegenerateFitError):
        fit_sphere(p)


@pytest.mark.parametrize("kwargs", [dict(robust="yes"), dict(max_iterations=0),
                                    dict(max_iterations=10.0)])
def test_bad_settings_raise(kwargs):
    points = cap(R_MODEL, grid_xy(3e-3, 10), CENTER)
    with pytest.raises(ConfigurationError, match="expected"):
        fit_sphere(points, **kwargs)


# --- a Sphere is valid by construction (issue "Bad input") ---------------------------------

@pytest.mark.parametrize("center, radius", [
    ([np.nan, 0.0, 0.0], 0.012), ([0.0, np.inf, 0.0], 0.012), ([0.0, 0.0], 0.012),
    ("abc", 0.012), (None, 0.012), ([0.0, 0.0, 0.0], np.nan), ([0.0, 0.0, 0.0], np.inf),
    ([0.0, 0.0, 0.0], 0.0), ([0.0, 0.0, 0.0], -0.012), ([0.0, 0.0, 0.0], "0.012")])
def test_sphere_with_a_bad_centre_or_radius_is_refused_at_construction(center, radius):
    """A NaN centre or radius used to flow through correct_curvature and initial_alignment."""
    with pytest.raises(InvalidCloudError, match=r"Sphere\.(center|radius): expected a finite"):
        Sphere(center=center, radius=radius, rms=0.0)


def test_sphere_centre_is_a_read_only_float_copy():
    c = [1, 2, 3]
    s = Sphere(center=c, radius=1, rms=0.0)
    assert s.center.dtype == np.float64 and not s.center.flags.writeable
    assert s.residuals(np.array([[1.0, 2.0, 5.0]]))[0] == 1.0
