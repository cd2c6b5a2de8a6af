import numpy as np
import pytest
from analytic import apply, grid_xy, rigid, rotation_angle_deg

from octreg import (
    InvalidCloudError,
    Landmarks,
    MissingLandmarkError,
    OctregError,
    fit_sphere,
    initial_alignment,
)
from octreg.alignment import rotation_between, signed_angle_about
from sim.eye import model_eye


def _target():
    eye = model_eye()
    pts = eye.surface(grid_xy(5e-3, 80))
    lm = eye.surface(eye.landmarks_xy())
    return pts, Landmarks(lm[0], lm[1])


@pytest.mark.parametrize("yaw_deg", [-170.0, -90.0, -30.0, -1.0, 0.0, 1.0, 30.0, 90.0, 170.0])
def test_known_rotation_and_tilt_come_back(yaw_deg):
    tgt, lm_tgt = _target()
    T_src_tgt = rigid(np.deg2rad(5.0) * np.array([0.6, 0.8, 0.0]), [3e-3, -2e-3, 1e-3]) @ \
        rigid([0.0, 0.0, np.deg2rad(yaw_deg)], [0.0, 0.0, 0.0])
    src = apply(T_src_tgt, tgt)
    lm_src = lm_tgt.transformed(T_src_tgt)
    T = initial_alignment(src, lm_src, lm_tgt, fit_sphere(src), fit_sphere(tgt))
    T_true = np.linalg.inv(T_src_tgt)
    assert rotation_angle_deg(T[:3, :3], T_true[:3, :3]) < 0.05
    assert np.abs(apply(T, src) - tgt).max() < 1e-6


def test_eq5_sign_is_kept():
    z = np.array([0.0, 0.0, 1.0])
    a = np.array([1.0, 0.0, 0.3])
    for deg in (-170.0, -45.0, 45.0, 170.0):
        b = np.array([np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg)), -0.2])
        assert np.rad2deg(signed_angle_about(a, b, z)) == pytest.approx(deg, abs=1e-12)


def test_rodrigues_aligns_vectors_including_antiparallel():
    rng = np.random.default_rng(3)
    for a, b in [rng.normal(size=(2, 3)) for _ in range(20)] + [(np.array([0, 0, 1.0]),
                                                                 np.array([0, 0, -2.0]))]:
        R = rotation_between(a, b)
        np.testing.assert_allclose(R @ a / np.linalg.norm(a), b / np.linalg.norm(b), atol=1e-12)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)


def test_missing_landmarks_raise():
    tgt, lm = _target()
    s = fit_sphere(tgt)
    with pytest.raises(MissingLandmarkError, match="Landmarks"):
        initial_alignment(tgt, None, lm, s, s)
    with pytest.raises(MissingLandmarkError, match="onh"):
        Landmarks(lm.fovea, [np.nan, 0.0, 0.0])
    with pytest.raises(MissingLandmarkError, match="fovea"):
        Landmarks(None, lm.onh)
    with pytest.raises(InvalidCloudError, match="sphere_tgt"):
        initial_alignment(tgt, lm, lm, s, s.center)
    with pytest.raises(InvalidCloudError, match="4x4"):
        lm.transformed(np.eye(3))


def test_onh_on_the_visual_axis_raises():
    tgt, lm = _target()
    s = fit_sphere(tgt)
    on_axis = Landmarks(lm.fovea, lm.fovea + 1e-3 * (s.center - lm.fovea))
    with pytest.raises(MissingLandmarkError, match="visual axis"):
        initial_alignment(tgt, on_axis, lm, s, s)


def test_upside_down_cloud_raises():
    tgt, lm = _target()
    s = fit_sphere(tgt)
    flipped = rigid([np.pi, 0.0, 0.0], [0.0, 0.0, 0.0])
    src, lm_src = apply(flipped, tgt), lm.transformed(flipped)
    wrong_sphere = fit_sphere(src)
    bad = type(wrong_sphere)(center=2 * lm_src.fovea - wrong_sphere.center, radius=wrong_sphere.radius,
                             rms=0.0)
    with pytest.raises(OctregError, match="bowl"):
        initial_alignment(src, lm_src, lm, bad, s)
