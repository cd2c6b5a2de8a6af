"""Robot error (sim.robots.error): off = bit-identical, calibration errors of the closed-form
size, encoder statistics, backlash on reversals, compliance = load / stiffness, determinism,
clear errors."""

import hashlib

import numpy as np
import pytest
from analytic import serpentine

from sim import motion, servo
from sim.errors import ConfigurationError
from sim.robots import REALISTIC_ERRORS, Encoder, RobotError, make_rig, rcm4dof
from sim.robots.error import play

T_RCM = rcm4dof.base_pose([0.0, 0.0, 0.02], [0.0, 0.0, -1.0])    # RCM 20 mm above the grid
OFFSET = np.array([3.3e-7, -2.1e-7, 1.3e-7])                       # off SHER's encoder lattice
EXACT5, EXACT4 = (Encoder(0.0),) * 5, (Encoder(0.0),) * 4
# sha256 of a 2 x 2 mm, 0.5 mm serpentine DrivenPath (rng 3) before the error model existed;
# physics: since the servo setpoint's IK knots lie every 0.2 mm (sim.motion.knot_times)
DIGESTS = {
    ("sher", "kinematic"): "3b9db9d39d1849a13d4a947bf0861d96471d7b69b3f3fb1af95310d08c255164",
    ("sher", "physics"): "4c2c82dd6e13e0a9d966bfc7eed2edf295d236b5f28dfbb9d256464b12f65310",
    ("rcm4dof", "kinematic"): "4609ac0df11d8f61ba91dc941b327cac7b4b9e5e2071a29343fb3dc1e4724896",
    ("rcm4dof", "physics"): "6d0d1c576ebd1b766547334243ae16adcc7553a1d6e81f5e9820117816e7d7fd",
}


@pytest.fixture(scope="module")
def rigs():
    sher = make_rig("sher", "iioct_probe")
    return {"sher": sher, "rcm4dof": make_rig("rcm4dof", "iioct_probe", T_RCM)}


def _grid(rig, side=2e-3, spacing=0.5e-3):
    if rig.spec.name == "rcm4dof":
        return serpentine(side, spacing, np.zeros(3))
    return serpentine(side, spacing, rig.kin.tip(np.zeros(5))[0] + OFFSET)


def _digest(d):
    h = hashlib.sha256()
    for a in (d.times, d.positions, d.directions, d.joint_positions, d.commanded,
              d.truth.positions, d.truth.directions, d.truth.joint_positions):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _drive(rig, error=None, seed=0, mode="kinematic", **kw):
    drawn = None if error is None else error.draw(rig, np.random.default_rng(seed))
    return motion.drive(rig, kw.pop("waypoints", _grid(rig)), np.random.default_rng(3),
                        mode=mode, robot_error=drawn, **kw), drawn


@pytest.mark.parametrize("key", sorted(DIGESTS))
def test_off_is_bit_identical_to_before(rigs, key):
    name, mode = key
    assert _digest(_drive(rigs[name], mode=mode)[0]) == DIGESTS[key]
    if mode == "kinematic":               # an all-off spec changes nothing either
        assert _digest(_drive(rigs[name], RobotError(), mode=mode)[0]) == DIGESTS[key]


def test_sher_link_errors_give_the_constant_offset_of_the_chain(rigs):
    rig = rigs["sher"]
    d, err = _drive(rig, RobotError(link_std=1e-4, encoders=EXACT5))
    R_tip = rig.kin.forward(np.zeros(5))[:3, :3]
    # joint frames are unrotated at roll = tilt = 0; the tip row is in the tip frame
    expected = err.translations[:5].sum(axis=0) + R_tip @ err.translations[5]
    np.testing.assert_allclose(d.positions - d.truth.positions,
                               np.tile(expected, (len(d.times), 1)), atol=1e-12)
    np.testing.assert_allclose(d.commanded - d.truth.positions, d.positions - d.truth.positions,
                               atol=1e-11)
    assert np.linalg.norm(expected) > 1e-4


def test_rcm_pitch_offset_rotates_the_tip_about_the_rcm(rigs):
    rig = rigs["rcm4dof"]
    d, err = _drive(rig, RobotError(offset_std=(1e-3, 0.0, 0.0, 0.0), encoders=EXACT4))
    o = err.offsets[0]
    base = (d.positions - T_RCM[:3, 3]) @ T_RCM[:3, :3]        # measured tips, base frame
    lever = np.hypot(base[:, 1], base[:, 2])                     # distance from the pitch axis
    chord = np.linalg.norm(d.positions - d.truth.positions, axis=1)
    np.testing.assert_allclose(chord, 2 * lever * np.sin(abs(o) / 2), rtol=1e-7)
    assert np.all(np.abs(chord - abs(o) * lever) < 1e-9)         # ~ offset x lever arm
    assert chord.mean() > 10e-6


def test_encoder_noise_and_quantisation_statistics(rigs):
    rig = rigs["sher"]
    d, _ = _drive(rig, RobotError(encoders=(Encoder(0.0, 1e-6),) * 5),
                  waypoints=_grid(rig, spacing=0.1e-3))
    e = (d.joint_positions - d.truth.joint_positions)[:, :3]
    assert e.std() == pytest.approx(1e-6, rel=0.05)
    assert abs(e.mean()) < 5 * 1e-6 / np.sqrt(e.size)
    # a sample step (speed / 50 Hz) incommensurate with the 5 µm counts: x is uniform in a count
    d, _ = _drive(rig, RobotError(encoders=(Encoder(5e-6),) * 5),
                  waypoints=_grid(rig, spacing=0.1e-3), speed=2.1234567e-3)
    read, true = d.joint_positions[:, :3], d.truth.joint_positions[:, :3]
    np.testing.assert_allclose(read / 5e-6, np.round(read / 5e-6), atol=1e-6)
    assert np.max(np.abs(read - true)) <= 2.5e-6 + 1e-12
    assert (read - true)[:, 0].std() == pytest.approx(5e-6 / np.sqrt(12), rel=0.1)


@pytest.mark.parametrize("name", ["sher", "rcm4dof"])
def test_tip_noise_moves_the_tip_by_its_std_through_each_joint(rigs, name):
    """robot.encoder_noise_um: each joint's reading noise x its lever at home (the Jacobian
    column's length) is the tip noise; a joint that does not move the tip keeps its own."""
    rig = rigs[name]
    d, drawn = _drive(rig, RobotError(tip_noise=3e-6), waypoints=_grid(rig, spacing=0.1e-3))
    lever = np.linalg.norm(rig.kin.jacobian(np.array(rig.spec.home))[:3], axis=0)
    e = d.joint_positions - d.truth.joint_positions
    moving = lever > 1e-6
    assert moving.sum() >= 3
    for j in np.flatnonzero(moving):
        quantum = rig.spec.encoders[j].resolution * lever[j] / np.sqrt(12)
        expected = np.hypot(3e-6, quantum)             # noise, then the encoder's counts
        assert e[:, j].std() * lever[j] == pytest.approx(expected, rel=0.08)
    for j in np.flatnonzero(~moving):
        assert drawn.encoders[j] == rig.spec.encoders[j]
    with pytest.raises(ConfigurationError, match="tip_noise"):
        RobotError(tip_noise=-1e-6)


def test_play_operator_closed_form():
    q = np.array([0.0, 1.0, 2.0, 1.5, 1.0, 0.0])[:, None]
    np.testing.assert_allclose(play(q, np.array([1.0]))[:, 0], [0.0, 0.5, 1.5, 1.5, 1.5, 0.5])


def test_backlash_flips_only_on_reversals_by_the_dead_band(rigs):
    rig, b = rigs["sher"], 4e-6
    d, _ = _drive(rig, RobotError(backlash=(b, b, 0.0, 0.0, 0.0), encoders=EXACT5),
                  waypoints=serpentine(2e-3, 0.25e-3, rig.kin.tip(np.zeros(5))[0]))
    e = d.positions - d.truth.positions                 # motor - link, per stage axis
    np.testing.assert_allclose(e[:, 2], 0.0, atol=1e-15)
    y_moved = np.flatnonzero(np.abs(d.truth.joint_positions[:, 1]
                                    - d.truth.joint_positions[0, 1]) > b)[0]
    np.testing.assert_allclose(e[y_moved:, 1], b / 2, atol=1e-12)        # monotonic: a lag only
    x = d.joint_positions[:, 0]
    full = np.isclose(np.abs(e[:, 0]), b / 2, atol=1e-12)
    assert full.mean() > 0.95                                            # only turns are not
    flips = np.count_nonzero(np.diff(np.sign(e[full, 0])) != 0)
    reversals = np.count_nonzero(np.diff(np.sign(np.diff(x)[np.abs(np.diff(x)) > 1e-9])) != 0)
    assert flips == reversals == 8                                       # 9 rows
    assert np.all(np.sign(e[1:, 0])[np.diff(x) > 1e-9] >= 0)             # +x: link lags


def test_compliance_deflection_is_load_over_stiffness(rigs):
    rig, k, F = rigs["sher"], 2e5, 0.3
    d, err = _drive(rig, RobotError(stiffness=(k, k, k, np.inf, np.inf), tip_force=(F, 0, -F),
                                    encoders=EXACT5))
    np.testing.assert_allclose(d.truth.positions - d.positions,
                               np.tile([F / k, 0.0, -F / k], (len(d.times), 1)), atol=1e-12)
    rcm = rigs["rcm4dof"]
    q = np.array([[0.1, -0.2, 0.015, 0.0]])
    drawn = RobotError(stiffness=(1e3, 1e3, 1e5, np.inf), tip_force=(0.0, 0.01, 0.0)).draw(
        rcm, np.random.default_rng(0))
    tip = rcm.kin.tip(q[0])[0]                                   # base frame, RCM at origin
    moment = np.cross(tip, T_RCM[:3, :3].T @ [0.0, 0.01, 0.0])
    assert drawn.deflection(rcm, q)[0, 0] == pytest.approx(moment[0] / 1e3, rel=1e-9)


def test_physics_servos_track_the_nominal_model(rigs):
    rig = rigs["rcm4dof"]
    d, err = _drive(rig, RobotError(offset_std=(1e-3, 0.0, 0.0, 0.0)), seed=1, mode="physics")
    off = np.linalg.norm(d.truth.positions - d.commanded, axis=1).mean()
    assert np.linalg.norm(d.positions - d.commanded, axis=1).mean() < 2e-6
    assert off == pytest.approx(abs(err.offsets[0]) * 0.02, rel=0.1)    # tips ~20 mm from RCM


def test_servo_to_reaches_the_target_in_the_nominal_model(rigs):
    rig = make_rig("sher", "needle")
    drawn = RobotError(link_std=1e-4).draw(rig, np.random.default_rng(2))
    start = rig.kin.tip(np.zeros(5))[0]
    result = servo.servo_to(rig, start + [2e-4, -1e-4, 5e-5], np.random.default_rng(0),
                             robot_error=drawn)
    assert result.error < 1e-6
    assert result.truth_error > 50e-6                             # the calibration error


def test_same_seed_same_error_and_realistic_presets(rigs):
    for name, rig in rigs.items():
        spec = REALISTIC_ERRORS[name]
        hash(spec)
        a, b = (spec.draw(rig, np.random.default_rng(5)) for _ in range(2))
        np.testing.assert_array_equal(a.translations, b.translations)
        np.testing.assert_array_equal(a.offsets, b.offsets)
        c = spec.draw(rig, np.random.default_rng(6))
        assert not np.array_equal(a.translations, c.translations)
        assert _digest(_drive(rig, spec, seed=5)[0]) == _digest(_drive(rig, spec, seed=5)[0])


@pytest.mark.parametrize("kwargs, message", [
    ({"link_std": -1e-6}, "link_std: expected >= 0, got [-1e-06]"),
    ({"angle_std": float("nan")}, "angle_std: expected >= 0"),
    ({"stiffness": (1e5, 0.0, 1e5, 1.0, 1.0)}, "stiffness: expected > 0 (inf = rigid)"),
    ({"backlash": (0.0, -1.0, 0.0, 0.0, 0.0)}, "backlash: expected >= 0"),
    ({"tip_force": (1.0, 0.0)}, "tip_force: expected 3 components [N], got 2"),
    ({"encoders": (1e-6,) * 5}, "encoders: expected a tuple of Encoder"),
])
def test_bad_values_say_expected_and_got(kwargs, message):
    with pytest.raises(ConfigurationError, match=message.replace("[", r"\[").replace("(", r"\(")
                       .replace(")", r"\)").replace("+", r"\+")):
        RobotError(**kwargs)


def test_wrong_joint_count_names_the_joints(rigs):
    with pytest.raises(ConfigurationError, match=r"backlash: expected 4 values, one per joint "
                       r"of rcm4dof \['rcm_pitch', 'rcm_yaw', 'insertion', 'roll'\], got 5"):
        RobotError(backlash=(0.0,) * 5).draw(rigs["rcm4dof"], np.random.default_rng(0))
