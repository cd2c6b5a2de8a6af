import dataclasses
import inspect

import numpy as np
import open3d as o3d
import pytest
from analytic import apply, cap, grid_xy, rigid, rotation_angle_deg

from octreg import (
    ConfigurationError,
    ICPConfig,
    InvalidCloudError,
    RegistrationFailedError,
    TooFewPointsError,
    estimate_normals,
    icp_point_to_plane,
)
from sim.eye import model_eye

EYE = model_eye()
FOVEA = np.array([0.0, 0.0, -EYE.radius])


def _about(point, rotvec, t):
    """Rotation by rotvec about ``point`` followed by translation t."""
    return rigid([0, 0, 0], point + np.asarray(t)) @ rigid(rotvec, [0, 0, 0]) @ \
        rigid([0, 0, 0], -point)


@pytest.fixture(scope="module")
def eye_pair():
    """Noise-free target (40 401 points) and an offset resampling of the same retina."""
    tgt = EYE.surface(grid_xy(5e-3, 201))
    src_true = EYE.surface(grid_xy(4.9e-3, 150) + 13e-6)
    return tgt, src_true


def _axis(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("coarse_distance", [None, 640e-6])
def test_recovers_200um_2deg_within_2um_on_fiducials(eye_pair, coarse_distance):
    tgt, src_true = eye_pair
    T_true = _about(FOVEA, np.deg2rad(2.0) * _axis([1, 2, 0.5]), 200e-6 * _axis([1, -1, 1]))
    src = apply(np.linalg.inv(T_true), src_true)            # T_true maps src onto tgt
    res = icp_point_to_plane(src, tgt, coarse_distance=coarse_distance)
    fid_tgt = EYE.surface(np.asarray(EYE.fiducials_xy))
    fid_src = apply(np.linalg.inv(T_true), fid_tgt)
    err = np.linalg.norm(apply(res.T, fid_src) - fid_tgt, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 2e-6
    assert rotation_angle_deg(res.T[:3, :3], T_true[:3, :3]) < 0.02
    assert res.iterations > 1


def test_paper_single_stage_does_not_capture_200um(eye_pair):
    tgt, src_true = eye_pair
    T_true = _about(FOVEA, [0, 0, 0], [0, 0, 200e-6])
    src = apply(np.linalg.inv(T_true), src_true)
    with pytest.raises(RegistrationFailedError, match="correspondences"):
        icp_point_to_plane(src, tgt, coarse_distance=None)


def test_bare_cap_rotation_about_centre_is_unobservable():
    """ICP reports fitness 1.0 while still 2 deg off; the conditioning shows why."""
    tgt = cap(EYE.radius, grid_xy(2e-3, 201))                # 20 µm spacing
    src_true = cap(EYE.radius, grid_xy(1.5e-3, 60) + 7e-6)
    T_true = rigid(np.deg2rad(2.0) * _axis([1, 1, 0]), [0, 0, 0])      # about the centre
    res = icp_point_to_plane(apply(np.linalg.inv(T_true), src_true), tgt)
    assert res.fitness == 1.0
    assert rotation_angle_deg(res.T[:3, :3], T_true[:3, :3]) > 1.0
    featured = icp_point_to_plane(EYE.surface(grid_xy(1.5e-3, 60) + 7e-6),
                                  EYE.surface(grid_xy(2e-3, 201)))
    assert res.condition_number > 20 * featured.condition_number
    # the weakest direction (L w, t) about the source centroid m is a rotation about the
    # sphere centre c = 0: t = w x (m - c)
    src = apply(np.linalg.inv(T_true), src_true)
    moved = apply(res.T, src)
    m = moved.mean(axis=0)
    L = np.sqrt(np.mean(np.sum((moved - m) ** 2, axis=1)))
    w = res.weakest_direction[:3] / L
    about_centre = np.concatenate([L * w, np.cross(w, m)])
    cosine = abs(about_centre @ res.weakest_direction) / np.linalg.norm(about_centre)
    assert cosine > 0.99


def test_agrees_with_open3d_registration_icp(eye_pair):
    """Independent implementation: open3d's point-to-plane ICP, same normals and criteria, on
    the problem centred on the target centroid as ours is."""
    tgt, src_true = eye_pair
    T_off = _about(FOVEA, np.deg2rad(0.1) * _axis([1, 0, 0]), [10e-6, -5e-6, 15e-6])
    src = apply(np.linalg.inv(T_off), src_true)
    ours = icp_point_to_plane(src, tgt, max_distance=100e-6, coarse_distance=None,
                              max_source_points=None, max_iterations=30, min_motion=0.0)
    c = tgt.mean(axis=0)
    pcd_s = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src - c))
    pcd_t = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt - c))
    pcd_t.normals = o3d.utility.Vector3dVector(estimate_normals(tgt - c))
    ref = o3d.pipelines.registration.registration_icp(
        pcd_s, pcd_t, 100e-6, np.eye(4),
        o3d.pipelines.registration.TransformationEstimationPointToPlane(),
        o3d.pipelines.registration.ICPConvergenceCriteria(1e-6, 1e-6, 30))
    T_ref = rigid([0, 0, 0], c) @ ref.transformation @ rigid([0, 0, 0], -c)
    assert np.abs(apply(ours.T, src) - apply(T_ref, src)).max() < 1e-9
    assert ours.fitness == pytest.approx(ref.fitness, abs=1e-12)
    assert ours.rmse == pytest.approx(ref.inlier_rmse, rel=1e-9)


@pytest.mark.parametrize("src, tgt, error", [
    (np.zeros((0, 3)), np.ones((100, 3)), TooFewPointsError),
    (np.full((100, 3), np.nan), np.ones((100, 3)), InvalidCloudError),
    (np.ones((100, 2)), np.ones((100, 3)), InvalidCloudError),
    (np.ones((100, 3)), np.ones((3, 3)), TooFewPointsError),
])
def test_bad_clouds_raise(src, tgt, error):
    with pytest.raises(error, match="expected"):
        icp_point_to_plane(src, tgt)


def test_bad_transform_raises(eye_pair):
    tgt, src = eye_pair
    with pytest.raises(InvalidCloudError, match="4x4"):
        icp_point_to_plane(src, tgt, T_init=np.eye(3))
    with pytest.raises(InvalidCloudError, match="4x4"):
        icp_point_to_plane(src, tgt, T_init="identity")


@pytest.mark.parametrize("kwargs, match", [
    (dict(max_distance=0.0), "max_distance"), (dict(max_distance="20e-6"), "max_distance"),
    (dict(max_distance=np.nan), "max_distance"), (dict(max_distance=-1e-6), "max_distance"),
    (dict(coarse_distance=1e-6), "coarse_distance"),
    (dict(coarse_distance=np.inf), "coarse_distance"),
    (dict(max_iterations=0), "max_iterations"), (dict(max_iterations=2.5), "max_iterations"),
    (dict(max_iterations="100"), "max_iterations"),
    (dict(relative_rmse=-1e-6), "relative_rmse"),
    (dict(relative_fitness=None), "relative_fitness"),
    (dict(max_source_points=0), "max_source_points"),
    (dict(normal_neighbours=2), "normal_neighbours"), (dict(min_motion=np.nan), "min_motion"),
    (dict(on_failure="ignore"), "on_failure: expected one of"),
])
def test_bad_parameters_raise_configuration_errors(eye_pair, kwargs, match):
    tgt, src = eye_pair
    with pytest.raises(ConfigurationError, match=match):
        icp_point_to_plane(src, tgt, **kwargs)
    with pytest.raises(ConfigurationError, match=match):
        ICPConfig(**kwargs)


def test_defaults_are_seed_000s_and_defined_once():
    """ICPConfig's field defaults are icp_point_to_plane's keyword defaults."""
    signature = inspect.signature(icp_point_to_plane).parameters
    for f in dataclasses.fields(ICPConfig):
        assert signature[f.name].default == f.default, f.name
    assert set(signature) - {f.name for f in dataclasses.fields(ICPConfig)} == \
        {"src", "tgt", "T_init"}
    cfg = ICPConfig()
    assert (cfg.max_distance, cfg.max_iterations, cfg.relative_rmse, cfg.coarse_distance) == \
        (20e-6, 100, 1e-6, None)
    assert (cfg.normal_neighbours, cfg.on_failure) == (30, "raise")


def test_far_apart_clouds_raise_instead_of_returning_identity(eye_pair):
    tgt, src = eye_pair
    with pytest.raises(RegistrationFailedError, match="correspondences"):
        icp_point_to_plane(src + [0.0, 0.0, 0.05], tgt)


@pytest.mark.parametrize("neighbours", [2, 30.0, "30"])
def test_estimate_normals_refuses_bad_neighbours(eye_pair, neighbours):
    with pytest.raises(ConfigurationError, match="neighbours"):
        estimate_normals(eye_pair[0], neighbours)


@pytest.mark.parametrize("offset", [1e3, 1e4])
def test_far_from_the_origin_gives_the_same_result_translated(offset):
    """1-10 km from the origin the uncentred normals and eq. 6 lost their precision: no
    correspondences. Centred, the result is the near-origin one translated, within this
    problem's own accuracy (~0.7 µm on the fiducials: the cap leaves one rotation weak)."""
    tgt = EYE.surface(grid_xy(3e-3, 101))
    src_true = EYE.surface(grid_xy(2.9e-3, 80) + 13e-6)
    T_true = _about(FOVEA, np.deg2rad(1.0) * _axis([1, 2, 0.5]), 100e-6 * _axis([1, -1, 1]))
    src = apply(np.linalg.inv(T_true), src_true)
    fid_tgt = EYE.surface(np.asarray(EYE.fiducials_xy)[:5] * 0.5)
    fid_src = apply(np.linalg.inv(T_true), fid_tgt)
    near = icp_point_to_plane(src, tgt, coarse_distance=320e-6)
    o = offset * _axis([1.0, -0.7, 0.3])
    far = icp_point_to_plane(src + o, tgt + o, coarse_distance=320e-6)
    assert np.abs(apply(far.T, fid_src + o) - o - apply(near.T, fid_src)).max() < 1e-6
    assert np.abs(apply(far.T, fid_src + o) - o - fid_tgt).max() < 2e-6
    assert far.fitness == pytest.approx(near.fitness, abs=0.01)


def test_overflowing_normal_equations_are_a_registration_failure():
    """Found by hypothesis (a rare pose, not reproduced by seed): non-finite normal equations
    of eq. 6 made numpy's lstsq raise LinAlgError ("SVD did not converge") out of ICP."""
    import octreg.icp as icp
    rng = np.random.default_rng(0)
    a = rng.normal(size=(8, 3)) * 1e160
    n = rng.normal(size=(8, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    with np.errstate(over="ignore", invalid="ignore"), \
            pytest.raises(RegistrationFailedError, match="finite update of eq. 6"):
        icp._solve_update(a, a + 1e150, n)
