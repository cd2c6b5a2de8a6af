import mujoco
import numpy as np
import pytest

from octreg import fit_sphere, iioct_points, mscan_distances
from sim.eye import preset
from sim.scan import scan
from sim.scene import build_scene
from sim.trajectories import pattern, subsample, subsample_mask


@pytest.fixture(scope="module", params=[("model_eye", "sher"), ("porcine", "rcm4dof")])
def scene(request):
    eye, robot = request.param
    return build_scene(preset(eye), robot, "iioct_probe")


def test_scene_compiles_and_steps_without_warnings(scene):
    m = scene.model
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    lo, hi = m.actuator_ctrlrange[:, 0], m.actuator_ctrlrange[:, 1]
    for _ in range(10):                                   # 1 s of seeded random control
        d.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(m, d, nstep=100)
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))
    assert np.isfinite(d.qpos).all()
    assert (m.opt.timestep, m.opt.integrator) == (1e-3, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)


def test_eye_and_robot_are_placed(scene):
    assert scene.closed_sky == (scene.rig.spec.name == "rcm4dof")
    np.testing.assert_allclose(scene.truth.sphere_center, scene.T_world_eye[:3, 3])
    tip, _ = scene.rig.true_tip(scene.data, np.array([scene.rig.spec.home]))
    assert 0 < np.linalg.norm(tip[0] - scene.truth.sphere_center) < scene.eye.radius
    if scene.rcm_world is not None:                      # RCM on the sclera, outside the retina
        r = np.linalg.norm(scene.rcm_world - scene.truth.sphere_center)
        assert r == pytest.approx(scene.eye.radius + 1e-3)
    assert scene.eye_geom("retina") >= 0


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_iioct_scan_sees_the_true_sphere(scene, mode):
    p = pattern("T1", 300e-6, scene.eye.onh)
    s = scan(scene, p, np.random.default_rng(1), mode=mode)
    spec = s.mscan.spec
    d = mscan_distances(s.mscan.mscan, spec.pixel_size, spec.threshold)
    ok = np.isfinite(d)
    assert ok.mean() > 0.98
    pts = iioct_points(s.motion.positions[ok], s.motion.directions[ok], d[ok])
    err = np.linalg.norm(pts - s.mscan.truth.points[ok], axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 10e-6                  # noise + pixel + encoders
    sphere = fit_sphere(pts)
    assert abs(sphere.radius - scene.eye.radius) < 15e-6
    assert np.linalg.norm(sphere.center - scene.truth.sphere_center) < 20e-6


def test_subsampled_scan_keeps_one_record_per_kept_sample(scene):
    dense = pattern("T2", 150e-6, scene.eye.onh)
    s = scan(scene, dense, np.random.default_rng(2))
    keep, _ = subsample_mask(dense, 300e-6)
    sub = s.select(keep)
    assert abs(len(sub.motion.times) - keep.sum()) <= 0.025 * keep.sum()   # spiral chords drift
    assert len(subsample(dense, 300e-6).xy) == keep.sum()


def test_same_seed_same_scan(scene):
    p = pattern("T2", 300e-6, scene.eye.onh)
    a = scan(scene, p, np.random.default_rng(5))
    b = scan(scene, p, np.random.default_rng(5))
    np.testing.assert_array_equal(a.mscan.mscan, b.mscan.mscan)
    np.testing.assert_array_equal(a.motion.positions, b.motion.positions)
