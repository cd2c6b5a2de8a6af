"""Path execution in physics and kinematic mode, sampling, determinism, seed 001's controller."""

import numpy as np
import pytest
from analytic import serpentine

from sim import motion, servo
from sim.kinematics import UnreachableTargetError
from sim.robots import make_rig, rcm4dof, sher

T_RCM = rcm4dof.base_pose([0.0, 0.0, 0.02], [0.0, 0.0, -1.0])    # RCM 20 mm above the grid


def _grid(rig, side=10e-3, spacing=1e-3):
    """A grid centred below the tool: SHER at its home tip (+ an off-lattice offset), RCM at
    the base of T_RCM."""
    if rig.spec.name == "rcm4dof":
        return serpentine(side, spacing, np.zeros(3))
    return serpentine(side, spacing, rig.kin.tip(np.zeros(5))[0] + [3.3e-7, -2.1e-7, 1.3e-7])


@pytest.fixture(scope="module", params=["sher", "rcm4dof"])
def rig(request):
    if request.param == "sher":
        return make_rig("sher", "needle")
    return make_rig("rcm4dof", "iioct_probe", T_RCM)


@pytest.fixture(scope="module")
def physics_run(rig):
    return motion.drive(rig, _grid(rig), np.random.default_rng(7), mode="physics")


def _rms(e):
    return float(np.sqrt(np.mean(np.sum(e ** 2, axis=1))))


def test_physics_tracks_grid_within_5um_rms(physics_run):
    acq = physics_run
    assert _rms(acq.truth.positions - acq.commanded) <= 5e-6
    assert acq.times[-1] == pytest.approx(60.0, abs=0.02)            # 120 mm at 2 mm/s


def test_samples_at_iioct_rate_with_shapes(physics_run, rig):
    acq, n = physics_run, len(rig.spec.joint_names)
    np.testing.assert_allclose(np.diff(acq.times), 1 / motion.DEFAULT_RATE, atol=1e-9)
    T = len(acq.times)
    assert acq.positions.shape == acq.directions.shape == acq.commanded.shape == (T, 3)
    assert acq.joint_positions.shape == acq.truth.joint_positions.shape == (T, n)
    np.testing.assert_allclose(np.linalg.norm(acq.directions, axis=1), 1.0, atol=1e-12)
    assert not acq.positions.flags.writeable


def test_measured_differs_from_truth_by_encoder_error_only(physics_run):
    acq = physics_run
    err = np.linalg.norm(acq.positions - acq.truth.positions, axis=1)
    assert 0 < err.max() < 3e-6


def test_same_seed_gives_identical_output(rig, physics_run):
    again = motion.drive(rig, _grid(rig), np.random.default_rng(7), mode="physics")
    for field in ("times", "positions", "directions", "joint_positions", "commanded"):
        assert np.array_equal(getattr(again, field), getattr(physics_run, field)), field
    for field in ("positions", "directions", "joint_positions"):
        assert np.array_equal(getattr(again.truth, field), getattr(physics_run.truth, field))


def test_kinematic_mode_follows_path_exactly(rig):
    acq = motion.drive(rig, _grid(rig), np.random.default_rng(0), mode="kinematic")
    np.testing.assert_allclose(acq.truth.positions, acq.commanded, rtol=0, atol=1e-9)
    other = motion.drive(rig, _grid(rig), np.random.default_rng(1), mode="kinematic")
    assert np.array_equal(other.truth.positions, acq.truth.positions)
    assert not np.array_equal(other.joint_positions, acq.joint_positions)   # encoder noise


def test_rcm_tool_direction_points_from_rcm():
    rig = make_rig("rcm4dof", "iioct_probe", T_RCM)
    acq = motion.drive(rig, _grid(rig, 4e-3, 2e-3), np.random.default_rng(0), "kinematic")
    from_rcm = acq.truth.positions - T_RCM[:3, 3]
    from_rcm /= np.linalg.norm(from_rcm, axis=1, keepdims=True)
    np.testing.assert_allclose(acq.truth.directions, from_rcm, atol=1e-9)


def test_sher_servo_reaches_within_1um():
    rig = make_rig("sher", "needle")
    rng = np.random.default_rng(11)
    start = rig.kin.tip(np.zeros(5))[0]
    bound = 1e-6 + np.sqrt(3) * (0.5 + 4 * sher.STAGE_ENCODER_NOISE / 1e-6) * 1e-6
    for offset in ([2e-3, -1e-3, 0.5e-3], [-0.3e-3, 0.7e-3, -1.2e-3]):
        result = servo.servo_to(rig, start + offset, rng)
        assert result.error < 1e-6                                   # as the encoders see it
        assert result.truth_error < bound                            # encoder resolution
        np.testing.assert_allclose(result.q[3:], 0.0, atol=1e-9)      # stages only (seed 001)


def test_timed_path_and_bad_inputs():
    path = motion.timed_path([[0, 0, 0], [0, 0, 0], [3e-3, 4e-3, 0]], speed=1e-3)
    np.testing.assert_allclose(path.times, [0.0, 5.0])
    np.testing.assert_allclose(path.at([2.5])[0], [1.5e-3, 2e-3, 0])
    with pytest.raises(motion.MotionError, match=r"\(N, 3\)"):
        motion.timed_path(np.zeros((4, 2)))
    with pytest.raises(motion.MotionError, match="two distinct"):
        motion.timed_path(np.zeros((3, 3)))
    with pytest.raises(motion.MotionError, match="mode"):
        motion.drive(make_rig("sher"), np.eye(3) * 1e-3, np.random.default_rng(0), "fast")


def test_unreachable_path_names_the_time():
    rig = make_rig("sher", "iioct_probe")
    tip = rig.kin.tip(np.zeros(5))[0]
    waypoints = np.array([tip, tip + [0.04, 0.0, 0.0]])                 # past the x travel
    with pytest.raises(UnreachableTargetError, match=r"t = \d+\.\d+ s.*µm off"):
        motion.drive(rig, waypoints, np.random.default_rng(0), mode="kinematic")


def _cap_raster(radius=10e-3, side=10e-3, spacing=50e-6, lines=5):
    """A raster on a sphere of ``radius`` (as the T1 cap), waypoints every ``spacing``."""
    x = np.arange(-side / 2, side / 2 + 1e-12, spacing)
    rows = [np.column_stack([x if k % 2 == 0 else x[::-1], np.full_like(x, y)])
            for k, y in enumerate(np.linspace(-side / 2, side / 2, lines))]
    xy = np.vstack(rows)
    return np.column_stack([xy, radius - np.sqrt(radius ** 2 - np.sum(xy ** 2, axis=1))])


def test_knots_keep_corners_and_bound_the_chord_bow():
    path = motion.timed_path(_cap_raster())
    times = np.arange(0.0, path.duration, 1 / 50.0)
    knots = motion.knot_times(path, times)
    corners = path.times[1:-1][np.abs(np.diff(path.waypoints[:, 1]))[1:] > 0]
    assert np.isin(corners, knots).all()                 # the raster's turn-arounds
    assert len(knots) < 0.5 * len(path.times)            # not every waypoint
    setpoint = np.column_stack([np.interp(times, knots, path.at(knots)[:, k]) for k in range(3)])
    bow = np.linalg.norm(setpoint - path.at(times), axis=1).max()
    # a 10 mm cap turns 1.15 deg per 0.2 mm: bow L * turn / 8 = 0.5 µm (knot_times)
    assert 0.1e-6 < bow < 0.6e-6


def test_knots_at_every_sharp_turn_of_a_zigzag():
    w = np.column_stack([np.arange(40) * 1e-4, (np.arange(40) % 2) * 1e-5, np.zeros(40)])
    path = motion.timed_path(w)
    knots = motion.knot_times(path, np.arange(0.0, path.duration, 0.02))
    assert np.isin(path.times, knots).all()              # 11 deg turns > KNOT_TURN


def test_physics_is_the_same_in_any_chunking():
    """Chunks run on a thread while the next knots are solved: the run does not depend on
    where the chunks break (state and warm start carried over)."""
    rig = make_rig("rcm4dof", "iioct_probe", T_RCM)
    path = motion.timed_path(serpentine(4e-3, 0.5e-3, np.zeros(3)))
    steps = np.round(np.arange(int(path.duration * 50) + 1) / (50 * rig.model.opt.timestep))
    steps = steps.astype(int)
    runs = [motion._simulate(rig, path, steps * rig.model.opt.timestep, steps, chunk=c)[0]
            for c in (2999, 20000, 10 ** 6)]
    assert all(np.array_equal(runs[0], r) for r in runs[1:])


@pytest.mark.parametrize("k", [3, 4, 5])
def test_least_norm_is_the_pseudo_inverse(k):
    """The servo's closed-form J+ e against numpy's SVD pinv (an independent implementation)
    on random (3, k) Jacobians, and on a rank-deficient one, where it takes the SVD."""
    rng = np.random.default_rng(k)
    for _ in range(500):
        J, e = rng.normal(size=(3, k)), rng.normal(size=3)
        expected = np.linalg.pinv(J) @ e
        assert np.abs(servo.least_norm(J, e) - expected).max() <= 1e-9 * np.abs(expected).max()
    flat = np.zeros((3, k))
    flat[0, 0] = flat[1, 1] = 1.0
    np.testing.assert_array_equal(servo.least_norm(flat, np.array([1.0, 2.0, 3.0]))[:2],
                                  [1.0, 2.0])
    assert servo.least_norm(flat, np.array([1.0, 2.0, 3.0]))[2:].tolist() == [0.0] * (k - 2)


def test_the_servo_reads_the_tip_as_the_rig_does():
    """servo_to's measured tip (Rig.measured_position, one reading) is Rig.measured_tip's,
    bit for bit, on a rig placed off the origin."""
    T = np.eye(4)
    T[:3, :3] = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    T[:3, 3] = [0.1, -0.2, 0.05]
    rig = make_rig("sher", T_world_base=T)
    q = np.array(rig.spec.home, dtype=float) + 1e-3
    np.testing.assert_array_equal(rig.measured_position(q), rig.measured_tip(q[None])[0][0])
