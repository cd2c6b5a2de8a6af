"""Ellipsoid fit and ellipsoidal curvature correction (octreg.ellipsoid, curvature_ellipsoid).

Bounds are measured, with margin: 20 seeded caps (20 000 points, 5 µm noise, 1 % outliers,
semi-axes 3–10 % apart, random pose) gave vertex curvatures within 0.13 %, the largest axis'
direction within 0.63°, semi-axes within 67 / 63 / 136 µm (axes[2] the weakest).
"""

import dataclasses

import numpy as np
import pytest
from analytic import apply, cap, gaussian_pit, grid_xy, rigid
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from octreg import (
    ConfigurationError,
    DegenerateFitError,
    Ellipsoid,
    InvalidCloudError,
    Landmarks,
    MissingLandmarkError,
    RegistrationFailedError,
    TooFewPointsError,
    correct_curvature,
    ellipsoid_correction,
    fit_ellipsoid,
    fit_sphere,
)
from octreg.curvature_ellipsoid import ellipsoid_map, fovea_foot, landmark_frame
from sim.eye import model_eye
from sim.oct.fan import eye_from_display_grid

C = 9.356e-3                                   # the model eye's radius [m]
AXES = np.array([1.07 * C, 1.03 * C, C])       # semi-axes 3–7 % apart
BARE = dict(pit_depth=0.0, cup_depth=0.0, rim_height=0.0, vessel_height=0.0, wires=())


def ellipsoid_cap(axes, xy, depth=None):
    """Points (N, 3) [m] on the ellipsoid (centre 0, principal axes = frame axes) along the
    lines from its centre through tangent coordinates xy (N, 2) at the vertex (0, 0, -a3);
    ``depth(xy)`` pushes them outward along the line (a pit)."""
    d = np.column_stack([xy, -np.full(len(xy), axes[2])])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rho = 1.0 / np.linalg.norm(d / axes, axis=1)
    return (rho + (0.0 if depth is None else depth(xy)))[:, None] * d


def noisy(p, axes, rng, noise, outliers=0.0):
    """Points moved along the ellipsoid normal by N(0, noise), ``outliers`` of them by up to
    +-1 mm."""
    n = p / axes ** 2
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    shift = rng.normal(scale=noise, size=len(p))
    k = int(outliers * len(p))
    shift[:k] += rng.uniform(-1e-3, 1e-3, k)
    return p + shift[:, None] * n


def angles_deg(R_a, R_b):
    """Angles (3,) [deg] between corresponding columns, sign ignored."""
    return np.rad2deg(np.arccos(np.clip(np.abs(np.sum(R_a * R_b, axis=0)), 0.0, 1.0)))


# --- fit ------------------------------------------------------------------------------------

@pytest.mark.parametrize("offset", [(0.0, 0.0), (1.5e-3, -1.0e-3)])
def test_exact_rotated_cap_is_recovered(offset):
    T = rigid([0.3, -0.2, 0.5], [1e-3, 2e-3, 3e-3])
    p = apply(T, ellipsoid_cap(AXES, grid_xy(5e-3, 81) + offset))
    e = fit_ellipsoid(p)
    np.testing.assert_allclose(e.axes, AXES, atol=0.1e-6)
    np.testing.assert_allclose(e.center, T[:3, 3], atol=0.1e-6)
    assert angles_deg(e.rotation, T[:3, :3]).max() < 0.01
    assert e.rms < 1e-9 and e.inlier_fraction == 1.0
    assert np.linalg.det(e.rotation) == pytest.approx(1.0)
    assert (p - e.center).mean(axis=0) @ e.rotation[:, 2] > 0      # column 2 toward the cap


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_cap_with_outliers_within_measured_bounds(seed):
    rng = np.random.default_rng(seed)
    axes = C * np.array([1 + rng.uniform(0.03, 0.10), 1 + rng.uniform(0.0, 0.03), 1.0])
    T = rigid(Rotation.random(random_state=seed).as_rotvec(), rng.uniform(-5e-3, 5e-3, 3))
    xy = rng.uniform(-5e-3, 5e-3, (20000, 2))
    p = apply(T, noisy(ellipsoid_cap(axes, xy), axes, rng, 5e-6, outliers=0.01))
    e = fit_ellipsoid(p)
    k_true = axes[2] / axes[:2] ** 2
    np.testing.assert_allclose(e.vertex_curvatures, k_true, rtol=0.003)
    assert angles_deg(e.rotation, T[:3, :3])[0] < 1.5
    assert (np.abs(e.axes - axes) < [150e-6, 150e-6, 300e-6]).all()
    assert e.inlier_rms == pytest.approx(5e-6, rel=0.05)
    assert 0.985 < e.inlier_fraction < 0.995                         # the outliers rejected


def test_sphere_gives_equal_axes():
    rng = np.random.default_rng(3)
    center = np.array([1e-3, -2e-3, 5e-3])
    p = cap(C, grid_xy(5e-3, 100), center)
    p += rng.normal(scale=2e-6, size=(len(p), 1)) * (p - center) / C
    e = fit_ellipsoid(p)
    np.testing.assert_allclose(e.axes, C, atol=20e-6)
    assert np.ptp(e.axes) < 40e-6
    np.testing.assert_allclose(e.center, center, atol=30e-6)


def test_exact_sphere_is_the_sphere():
    p = cap(C, grid_xy(5e-3, 41), (1e-3, -2e-3, 5e-3))
    e, s = fit_ellipsoid(p), fit_sphere(p)
    np.testing.assert_allclose(e.axes, s.radius, atol=1e-8)
    np.testing.assert_allclose(e.residuals(p), s.residuals(p), atol=1e-9)


def test_hand_written_solver_matches_scipy_least_squares():
    """Independent minimisation of the same geometric residuals (no prior, no weights): on a
    well-determined cap the prior moves the fit by far less than 1 µm."""
    rng = np.random.default_rng(4)
    p = noisy(ellipsoid_cap(AXES, grid_xy(5e-3, 60)), AXES, rng, 1e-6)
    ours = fit_ellipsoid(p, robust=False)
    e0 = Ellipsoid(np.zeros(3), AXES, np.eye(3))

    def f(x):
        R = Rotation.from_rotvec(x[6:]).as_matrix()
        return Ellipsoid(x[:3], x[3:6], R).residuals(p)

    ref = least_squares(f, np.r_[1e-5, 0, 0, AXES * 1.01, 0, 0, 0.01], method="lm",
                        xtol=1e-15, ftol=1e-15).x
    assert np.abs(ours.axes - ref[3:6]).max() < 1e-6
    assert np.abs(ours.center - ref[:3]).max() < 1e-6
    assert np.abs(e0.residuals(p)).max() < 5e-6                     # the data are that cap


def test_prior_bounds_the_axial_semi_axis_of_a_flattened_display():
    """The fan display is no ellipsoid and does not determine axes[2]: unregularised it runs
    far out; the default prior keeps it within a few sphere radii, at little cost in fit."""
    eye = dataclasses.replace(model_eye(), semi_axes=tuple(AXES), **BARE)
    _, disp = eye_from_display_grid(eye, grid_xy(5e-3, 61))
    s, e = fit_sphere(disp), fit_ellipsoid(disp)
    loose = fit_ellipsoid(disp, axial_sigma=10.0)
    assert s.radius < e.axes[2] < 5 * s.radius < loose.axes[2]
    assert e.inlier_rms < loose.inlier_rms + 1e-6 < s.inlier_rms    # both beat the sphere
    np.testing.assert_allclose(e.vertex_curvatures, loose.vertex_curvatures, rtol=0.01)


def test_bad_input_is_rejected():
    p = ellipsoid_cap(AXES, grid_xy(5e-3, 11))
    with pytest.raises(TooFewPointsError, match="at least 9"):
        fit_ellipsoid(p[:8])
    with pytest.raises(InvalidCloudError, match="finite"):
        fit_ellipsoid(np.vstack([p, [np.nan, 0, 0]]))
    with pytest.raises(DegenerateFitError, match="fit_ellipsoid: no sphere.*coplanar"):
        fit_ellipsoid(np.column_stack([grid_xy(5e-3, 11), np.zeros(121)]))   # a plane
    for kwargs in ({"robust": 1}, {"max_iterations": 0}, {"axial_sigma": 0.0},
                   {"tilt_sigma": -1.0}):
        with pytest.raises(ConfigurationError, match="expected"):
            fit_ellipsoid(p, **kwargs)
    with pytest.raises(InvalidCloudError, match="semi-axes > 0"):
        Ellipsoid(np.zeros(3), [1e-2, -1e-2, 1e-2], np.eye(3))
    with pytest.raises(InvalidCloudError, match="rotation"):
        Ellipsoid(np.zeros(3), AXES, np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InvalidCloudError, match=r"\(3,\)"):
        Ellipsoid(np.zeros(2), AXES, np.eye(3))


# --- correction -----------------------------------------------------------------------------

def _landmarks(points, onh):
    """Landmarks: fovea at the vertex (the point nearest the cap axis), ONH as given."""
    return Landmarks(points[np.argmin(np.linalg.norm(points[:, :2], axis=1))], onh)


def test_spheres_reduce_to_correct_curvature():
    xy = grid_xy(5e-3, 61)
    src_pts = cap(20.6e-3, xy, (0.2e-3, -0.1e-3, 20.6e-3), depth=gaussian_pit(150e-6, 0.45e-3))
    s_src = fit_sphere(src_pts)
    T = rigid([0.4, -0.3, 1.2], [5e-3, -2e-3, 30e-3])            # the iiOCT's own frame
    s_tgt = fit_sphere(apply(T, cap(C, xy)))
    lm_src = _landmarks(src_pts, src_pts[0] + [0.0, 0.0, 1e-3])
    lm_tgt = Landmarks(*apply(T, np.array([[0, 0, -C], [4e-3, 0.3e-3, -C + 0.9e-3]])))
    ours = ellipsoid_correction(src_pts, Ellipsoid.from_sphere(s_src),
                                Ellipsoid.from_sphere(s_tgt), lm_src, lm_tgt)
    ref = correct_curvature(src_pts, s_src, s_tgt.radius, lm_src.fovea)
    assert np.abs(ours - ref).max() < 1e-9
    # the pipeline's lines, toward the fitted spheres' centres: the same for spheres
    toward = ellipsoid_map(Ellipsoid.from_sphere(s_src), Ellipsoid.from_sphere(s_tgt), lm_src,
                           lm_tgt, origin_src=s_src.center, origin_tgt=s_tgt.center)
    assert np.abs(toward(src_pts) - ref).max() < 1e-9


def _flattened_pair(seed):
    """A flattened ellipsoidal OCT cap with a pit (source) and the true retina (target), each
    in its own frame, with landmarks; the source is the target with each semi-axis scaled,
    sharing the vertex (the fovea) and the principal directions. Returns also the target as it
    should land in the OCT frame and the distance of each point from the fovea's line [m]."""
    rng = np.random.default_rng(seed)
    xy = grid_xy(5e-3, 81)
    onh_xy = np.array([[4e-3, 0.3e-3]])
    axes_src = AXES * [2.3, 2.1, 2.2]
    T_oct = rigid([0.05, -0.03, 0.7], [0.0, 0.0, axes_src[2]])   # the OCT frame, fovea at 0
    T_robot = rigid([0.4, -0.3, 1.2], [5e-3, -2e-3, 30e-3])
    src = apply(T_oct, ellipsoid_cap(axes_src, xy, depth=gaussian_pit(150e-6, 0.45e-3)))
    src += rng.normal(0, 0.5e-6, src.shape)
    tgt = apply(T_robot, ellipsoid_cap(AXES, xy))
    lm_src = Landmarks(*apply(T_oct, np.vstack([[0, 0, -axes_src[2]],
                                                 ellipsoid_cap(axes_src, onh_xy)])))
    lm_tgt = Landmarks(*apply(T_robot, np.vstack([[0, 0, -AXES[2]], ellipsoid_cap(AXES, onh_xy)])))
    truth = Ellipsoid(apply(T_oct, np.array([[0.0, 0.0, AXES[2] - axes_src[2]]]))[0], AXES,
                      T_oct[:3, :3])
    return src, tgt, lm_src, lm_tgt, truth, np.linalg.norm(xy, axis=1)


def test_flattened_ellipsoidal_cap_lands_on_the_target():
    src, tgt, lm_src, lm_tgt, truth, rho = _flattened_pair(5)
    emap = ellipsoid_map(fit_ellipsoid(src), fit_ellipsoid(tgt), lm_src, lm_tgt)
    out = emap(src)
    away = rho > 1.5e-3                                            # off the pit
    err = np.abs(truth.residuals(out[away]))
    s_src, s_tgt = fit_sphere(src), fit_sphere(tgt)
    err_sphere = np.abs(truth.residuals(
        correct_curvature(src, s_src, s_tgt.radius, lm_src.fovea)[away]))
    assert err.max() < 5e-6 and np.sqrt(np.mean(err ** 2)) < 2e-6
    assert err_sphere.max() > 10 * err.max()                        # sphere CC: tens of µm
    # the pit is deformed with the cloud, not projected away
    bottom = np.argmin(rho)
    assert truth.residuals(out[bottom][None])[0] == pytest.approx(150e-6, rel=0.05)
    np.testing.assert_allclose(emap(lm_src.fovea[None])[0], lm_src.fovea, atol=1e-6)
    np.testing.assert_allclose(emap.target.axes, AXES, rtol=1e-4)


def test_lines_toward_the_sphere_centre_still_land_the_cap_better_than_sphere_cc():
    """The pipeline's variant: lines toward the fitted sphere's centre (the ellipsoid's own
    centre is barely determined on a display)."""
    src, tgt, lm_src, lm_tgt, truth, rho = _flattened_pair(5)
    s_src, s_tgt = fit_sphere(src), fit_sphere(tgt)
    emap = ellipsoid_map(fit_ellipsoid(src), fit_ellipsoid(tgt), lm_src, lm_tgt,
                         origin_src=s_src.center, origin_tgt=s_tgt.center)
    away = rho > 1.5e-3
    err = np.abs(truth.residuals(emap(src)[away]))
    err_sphere = np.abs(truth.residuals(
        correct_curvature(src, s_src, s_tgt.radius, lm_src.fovea)[away]))
    assert np.sqrt(np.mean(err ** 2)) < 0.5 * np.sqrt(np.mean(err_sphere ** 2))


def test_map_moves_landmarks_with_the_cloud():
    src, tgt, lm_src, lm_tgt, _, _ = _flattened_pair(6)
    emap = ellipsoid_map(fit_ellipsoid(src), fit_ellipsoid(tgt), lm_src, lm_tgt)
    both = emap(np.vstack([src[:50], lm_src.as_array()]))
    np.testing.assert_array_equal(both[:50], emap(src[:50]))
    np.testing.assert_array_equal(both[50:], emap(lm_src.as_array()))


def test_landmark_frame_sits_on_the_surface():
    e = Ellipsoid([0.0, 0.0, AXES[2]], AXES, np.eye(3))
    lm = Landmarks([1e-4, 0.0, 2e-4], [4e-3, 0.3e-3, 1e-3])
    T = landmark_frame(e, lm)
    assert abs(e.residuals(T[:3, 3][None])[0]) < 1e-12
    np.testing.assert_allclose(T[:3, 3], fovea_foot(e, lm.fovea))
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert (lm.onh - T[:3, 3]) @ T[:3, 0] > 0 and abs((lm.onh - T[:3, 3]) @ T[:3, 1]) < 1e-12
    assert T[:3, 2] @ (e.center - T[:3, 3]) > 0                      # z toward the centre


def test_correction_errors():
    src, tgt, lm_src, lm_tgt, _, _ = _flattened_pair(7)
    e_src, e_tgt = fit_ellipsoid(src), fit_ellipsoid(tgt)
    with pytest.raises(MissingLandmarkError, match="Landmarks"):
        ellipsoid_correction(src, e_src, e_tgt, None, lm_tgt)
    normal = landmark_frame(e_src, lm_src)[:3, 2]
    on_normal = Landmarks(lm_src.fovea, fovea_foot(e_src, lm_src.fovea) + 2e-3 * normal)
    with pytest.raises(MissingLandmarkError, match="ONH away"):
        ellipsoid_correction(src, e_src, e_tgt, on_normal, lm_tgt)
    with pytest.raises(InvalidCloudError, match="octreg.Ellipsoid"):
        ellipsoid_correction(src, fit_sphere(src), e_tgt, lm_src, lm_tgt)
    with pytest.raises(InvalidCloudError, match=r"\(N, 3\)"):
        ellipsoid_correction(src[:, :2], e_src, e_tgt, lm_src, lm_tgt)
    far = np.array([[40e-3, 0.0, -5e-3]])                            # its line misses the target
    with pytest.raises(RegistrationFailedError, match="miss the ellipsoid"):
        ellipsoid_correction(far, e_src, e_tgt, lm_src, lm_tgt)


# --- the sim's ellipsoidal eye --------------------------------------------------------------

def _gap_after_best_pose(eye, points):
    """RMS radial gap [m] of points to the eye's retina after the best rigid motion."""
    def gap(x):
        R = Rotation.from_rotvec(x[:3]).as_matrix()
        return eye.radial_gap(points @ R.T + x[3:], wires=False)
    x = least_squares(gap, np.zeros(6), x_scale=[1e-2] * 3 + [1e-4] * 3, method="lm").x
    return float(np.sqrt(np.mean(gap(x) ** 2)))


def test_fan_display_of_an_ellipsoidal_eye_beats_sphere_cc():
    """Measured (bare eye, semi-axes 1.07 / 1.03 / 1 x 9.356 mm, 61 x 61 A-scans): sphere CC
    leaves ~7 µm RMS, ellipsoid CC ~5 µm; the rest is the display not being an ellipsoid."""
    eye = dataclasses.replace(model_eye(), semi_axes=tuple(AXES), **BARE)
    xy = grid_xy(5e-3, 61)
    _, disp = eye_from_display_grid(eye, xy)
    truth = apply(rigid([0.2, -0.4, 1.1], [0.01, -0.02, 0.05]), eye.surface(xy))
    lm_eye = eye.surface(eye.landmarks_xy())
    lm_src = Landmarks.from_array(eye_from_display_grid(eye, eye.landmarks_xy())[1])
    lm_tgt = Landmarks.from_array(apply(rigid([0.2, -0.4, 1.1], [0.01, -0.02, 0.05]), lm_eye))
    s_src, s_tgt = fit_sphere(disp), fit_sphere(truth)
    sphere_cc = correct_curvature(disp, s_src, s_tgt.radius, lm_src.fovea)
    ell_cc = ellipsoid_correction(disp, fit_ellipsoid(disp), fit_ellipsoid(truth), lm_src, lm_tgt)
    to_eye = lm_eye[0] - lm_src.fovea                               # display and eye share axes
    gap_sphere = _gap_after_best_pose(eye, sphere_cc + to_eye)
    gap_ell = _gap_after_best_pose(eye, ell_cc + to_eye)
    assert gap_ell < 0.85 * gap_sphere
    assert gap_ell < 7e-6 and gap_sphere < 12e-6
