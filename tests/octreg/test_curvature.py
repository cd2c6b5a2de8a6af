import numpy as np
import pytest
from analytic import cap, gaussian_pit, grid_xy

from octreg import (
    ConfigurationError,
    InvalidCloudError,
    OctregError,
    RegistrationFailedError,
    Sphere,
    correct_curvature,
    fit_sphere,
    target_sphere_center,
)
from sim.eye import model_eye
from sim.oct.fan import eye_from_display_grid

R_IIOCT = 9.356e-3
R_APPARENT = 20.6e-3
PIT = 150e-6


def _pit_depth(cloud: np.ndarray, bottom_index: int) -> float:
    """Depth of the pit bottom below the robust sphere of the cloud."""
    return float(fit_sphere(cloud).residuals(cloud[bottom_index][None])[0])


def _apparent_cap():
    xy = grid_xy(5e-3, 151)
    center = np.array([0.2e-3, -0.1e-3, R_APPARENT])           # fovea near the origin
    p = cap(R_APPARENT, xy, center, depth=gaussian_pit(PIT, 0.45e-3))
    return p, int(np.argmin(np.sum(xy ** 2, axis=1)))


def test_flattened_cap_with_pit_is_corrected():
    p, i_fovea = _apparent_cap()
    s = fit_sphere(p)
    corrected = correct_curvature(p, s, R_IIOCT, p[i_fovea])
    assert abs(fit_sphere(corrected).radius - R_IIOCT) < 20e-6
    before, after = _pit_depth(p, i_fovea), _pit_depth(corrected, i_fovea)
    assert before == pytest.approx(PIT, rel=0.01)
    assert after == pytest.approx(before, rel=0.05)              # it deforms, not projects


def test_fan_scan_display_of_model_eye_is_corrected():
    eye = model_eye()
    _, disp = eye_from_display_grid(eye, grid_xy(5e-3, 128))
    i_fovea = int(np.argmin(np.sum(disp[:, :2] ** 2, axis=1)))
    s = fit_sphere(disp)
    assert s.radius > 2 * eye.radius                              # the display is flattened
    corrected = correct_curvature(disp, s, eye.radius, disp[i_fovea])
    assert abs(fit_sphere(corrected).radius - eye.radius) < 20e-6
    assert _pit_depth(corrected, i_fovea) == pytest.approx(_pit_depth(disp, i_fovea), rel=0.05)


def test_points_on_the_source_sphere_land_on_the_target_sphere():
    smooth = cap(R_APPARENT, grid_xy(5e-3, 31), (0.2e-3, -0.1e-3, R_APPARENT))
    s = fit_sphere(smooth)
    fovea = s.center - [0, 0, s.radius]
    out = correct_curvature(smooth, s, R_IIOCT, fovea)
    c_t = target_sphere_center(s, R_IIOCT, fovea)
    np.testing.assert_allclose(np.linalg.norm(out - c_t, axis=1), R_IIOCT, atol=1e-12)
    assert out[:, 2].max() < c_t[2]                               # the lower hemisphere
    np.testing.assert_allclose(correct_curvature(fovea[None], s, R_IIOCT, fovea)[0], fovea,
                               atol=1e-15)


def test_target_sphere_touches_at_the_fovea_foot():
    p, i_fovea = _apparent_cap()
    s = fit_sphere(p)
    fovea = p[i_fovea]
    c_t = target_sphere_center(s, R_IIOCT, fovea)
    u = (s.center - fovea) / np.linalg.norm(s.center - fovea)
    foot = s.center - s.radius * u
    assert np.linalg.norm(foot - c_t) == pytest.approx(R_IIOCT, abs=1e-15)
    assert np.linalg.norm(np.cross(c_t - fovea, u)) < 1e-15       # centre on fovea -> c_src


def test_same_radius_is_the_identity():
    p, i_fovea = _apparent_cap()
    s = fit_sphere(p)
    np.testing.assert_allclose(correct_curvature(p, s, s.radius, p[i_fovea]), p, atol=1e-15)


def test_line_missing_the_target_sphere_raises():
    p = cap(20e-3, grid_xy(9e-3, 21), (0, 0, 20e-3))
    s = fit_sphere(p)
    with pytest.raises(RegistrationFailedError, match="miss the target sphere"):
        correct_curvature(p, s, 2e-3, s.center - [0, 0, s.radius])


@pytest.mark.parametrize("radius", [0.0, -1e-3, np.nan, "9e-3", None])
def test_bad_target_radius_raises(radius):
    p, i = _apparent_cap()
    with pytest.raises(ConfigurationError, match="target_radius"):
        correct_curvature(p, fit_sphere(p), radius, p[i])
    with pytest.raises(ConfigurationError, match="target_radius"):
        target_sphere_center(fit_sphere(p), radius, p[i])


def test_a_sphere_that_is_no_sphere_raises():
    p, i = _apparent_cap()
    with pytest.raises(InvalidCloudError, match="sphere_src: expected an octreg.Sphere"):
        correct_curvature(p, None, R_IIOCT, p[i])


def test_fovea_missing_or_at_centre_raises():
    p, _ = _apparent_cap()
    s = fit_sphere(p)
    with pytest.raises(OctregError, match="fovea"):
        correct_curvature(p, s, R_IIOCT, None)
    with pytest.raises(OctregError, match="fovea"):
        correct_curvature(p, s, R_IIOCT, s.center)


def test_point_at_the_sphere_centre_is_refused_not_nan():
    """The line from the sphere centre to itself has no direction: it divided by zero."""
    sphere = Sphere(center=np.zeros(3), radius=R_APPARENT, rms=0.0)
    fovea = np.array([0.0, 0.0, -R_APPARENT])
    points = np.array([[1e-3, 0.0, -0.99 * R_APPARENT], [0.0, 0.0, 0.0], fovea])
    with pytest.raises(InvalidCloudError, match=r"away from the OCT sphere centre.*1 at it "
                                                r"\(first at row 1\)"):
        correct_curvature(points, sphere, R_IIOCT, fovea)
    moved = correct_curvature(points[[0, 2]], sphere, R_IIOCT, fovea)
    assert np.isfinite(moved).all()
