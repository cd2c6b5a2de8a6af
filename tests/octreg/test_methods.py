"""Plugin registration methods (``octreg.register_with``) and the open3d baselines: a method's
pose or mapping is applied and judged like the built-in pipeline's; every bad outcome is a
MethodError naming the method."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from octreg import (
    ConfigurationError,
    Landmarks,
    MethodError,
    SurfaceCloud,
    chamfer_distance,
    mfme,
    register_with,
)
from octreg.baselines import fpfh_ransac, gicp, o3d_icp
from sim.eye import preset
from sim.synthetic import PairSettings, make_pair


def _pose(rotvec=(0.02, -0.01, 0.3), t=(1e-3, -2e-3, 0.5e-3)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _apply(T, p):
    return p @ T[:3, :3].T + T[:3, 3]


@pytest.fixture(scope="module")
def rigid_pair():
    """A featured retina cap (model eye, true radius) and a rigid copy of it: source in its own
    frame, target = T_true source, both with exact landmarks and fiducials."""
    pair = make_pair(preset("model_eye"), np.random.default_rng(3),
                     PairSettings(iioct_spacing=100e-6))
    m = pair.target
    T = _pose()
    source = SurfaceCloud(m.points, Landmarks.from_array(m.landmarks), m.fiducials)
    target = SurfaceCloud(_apply(T, m.points), Landmarks.from_array(_apply(T, m.landmarks)),
                          _apply(T, m.fiducials))
    return source, target, T


def test_a_returned_pose_is_applied_and_judged_like_the_pipeline(rigid_pair):
    source, target, T = rigid_pair
    res = register_with(lambda s, t, p: T, source, target, name="exact")
    np.testing.assert_allclose(res.registered, target.points, atol=1e-12)
    np.testing.assert_allclose(res.fiducials_registered, target.fiducials, atol=1e-12)
    assert res.mfme == pytest.approx(0.0, abs=1e-12)
    assert res.chamfer == pytest.approx(chamfer_distance(target.points, target.points, "auto",
                                                         axis_xy=target.landmarks.fovea[:2]))
    np.testing.assert_allclose(res.map_points(source.fiducials), target.fiducials, atol=1e-12)
    assert res.method == "exact" and res.mapping is None and "exact" in res.timings_s


def test_a_returned_mapping_moves_every_point_and_map_points_uses_it(rigid_pair):
    source, target, T = rigid_pair
    shift = np.array([0.0, 0.0, 30e-6])
    res = register_with(lambda s, t, p: (lambda q: _apply(T, q) + shift), source, target,
                        name="bent")
    np.testing.assert_allclose(res.registered, target.points + shift, atol=1e-12)
    assert res.mfme == pytest.approx(mfme(target.fiducials + shift, target.fiducials))
    np.testing.assert_allclose(res.map_points(source.points[:5]), target.points[:5] + shift,
                               atol=1e-12)
    np.testing.assert_array_equal(res.T_target_source, np.eye(4))


def test_params_reach_the_method(rigid_pair):
    source, target, T = rigid_pair
    seen = {}
    register_with(lambda s, t, p: seen.update(p) or T, source, target, {"k": 3})
    assert seen == {"k": 3}


def _raises(s, t, p):
    raise ZeroDivisionError("the plugin's own bug")


NAN = np.full((4, 4), np.nan)
BAD = {
    "raises": (_raises, "raised ZeroDivisionError: the plugin's own bug"),
    "nan pose": (lambda s, t, p: NAN, "NaN"),
    "wrong shape": (lambda s, t, p: np.eye(3), "shape (3, 3)"),
    "not homogeneous": (lambda s, t, p: np.ones((4, 4)), "last row"),
    "not an array": (lambda s, t, p: "identity", "got str"),
    "none": (lambda s, t, p: None, "got NoneType"),
    "mapping shape": (lambda s, t, p: (lambda q: q[:, :2]), "expected ("),
    "mapping nan": (lambda s, t, p: (lambda q: q * np.nan), "NaN"),
    "mapping drops points": (lambda s, t, p: (lambda q: q[1:]), "expected ("),
    "mapping raises": (lambda s, t, p: (lambda q: 1 / 0), "raised ZeroDivisionError"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_bad_outcome_is_a_method_error_naming_the_method(rigid_pair, case):
    source, target, _ = rigid_pair
    method, words = BAD[case]
    with pytest.raises(MethodError, match="'mine'") as info:
        register_with(method, source, target, name="mine")
    assert words in str(info.value)


@pytest.mark.parametrize("method", [o3d_icp, gicp])
def test_landmark_baselines_recover_a_rigid_pose(rigid_pair, method):
    """Exact landmarks, same shape: the initial alignment is almost exact and ICP keeps it."""
    source, target, T = rigid_pair
    res = register_with(method, source, target, name=method.__name__)
    tre = np.linalg.norm(res.fiducials_registered - target.fiducials, axis=1)
    assert tre.max() < 10e-6


def test_fpfh_ransac_needs_no_landmarks_and_repeats_with_its_seed(rigid_pair):
    source, target, T = rigid_pair
    wrong = Landmarks(fovea=source.landmarks.onh, onh=source.landmarks.fovea)   # ignored
    blind = SurfaceCloud(source.points, wrong, source.fiducials)
    a = register_with(fpfh_ransac, blind, target, {"seed": 1})
    b = register_with(fpfh_ransac, blind, target, {"seed": 1})
    # the same RANSAC draw; open3d's threaded ICP after it varies at ~1e-15
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, atol=1e-12)
    assert np.linalg.norm(a.fiducials_registered - target.fiducials, axis=1).max() < 50e-6


def test_a_baseline_refuses_an_unknown_parameter(rigid_pair):
    source, target, _ = rigid_pair
    with pytest.raises(ConfigurationError, match="max_distance_um"):
        gicp(source, target, {"max_distanse_um": 20})
