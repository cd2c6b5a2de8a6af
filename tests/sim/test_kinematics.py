"""Pinocchio kinematics against MuJoCo (same MJCF), the Jacobian, IK and the RCM invariant."""

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.errors import SimError
from sim.kinematics import UnreachableTargetError
from sim.robots import INSTRUMENTS, ROBOTS, make_rig, rcm4dof

COMBOS = [(r, i) for r in sorted(ROBOTS) for i in sorted(INSTRUMENTS)]
T_PLACED = rcm4dof.base_pose([0.01, -0.02, 0.05], [0.3, 0.2, -1.0])


@pytest.fixture(scope="module", params=COMBOS, ids=lambda c: "+".join(c))
def rig(request):
    robot, instrument = request.param
    return make_rig(robot, instrument, T_PLACED)


def _random_q(rig, rng, n):
    return rng.uniform(rig.kin.lower, rig.kin.upper, (n, len(rig.kin.lower)))


def test_fk_matches_mujoco_site(rig):
    """T_world_base @ pinocchio FK == MuJoCo's tip site, at 100 random configurations."""
    data = mujoco.MjData(rig.model)
    for q in _random_q(rig, np.random.default_rng(1), 100):
        data.qpos[rig.qpos_adr] = q
        mujoco.mj_kinematics(rig.model, data)
        T = rig.T_world_base @ rig.kin.forward(q)
        site = data.site(rig.tip_site)
        np.testing.assert_allclose(T[:3, 3], site.xpos, rtol=0, atol=1e-9)
        np.testing.assert_allclose(T[:3, :3], site.xmat.reshape(3, 3), rtol=0, atol=1e-9)


def test_pinocchio_limits_match_mujoco(rig):
    ranges = np.array([rig.model.joint(n).range for n in rig.spec.joint_names])
    np.testing.assert_allclose(rig.kin.lower, ranges[:, 0])
    np.testing.assert_allclose(rig.kin.upper, ranges[:, 1])


def test_jacobian_matches_finite_differences(rig):
    q = _random_q(rig, np.random.default_rng(2), 1)[0] * 0.9
    J, h = rig.kin.jacobian(q), 1e-7
    for k in range(len(q)):
        dq = np.zeros_like(q)
        dq[k] = h
        Tp, Tm = rig.kin.forward(q + dq), rig.kin.forward(q - dq)
        np.testing.assert_allclose((Tp[:3, 3] - Tm[:3, 3]) / (2 * h), J[:3, k], atol=1e-7)
        dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ rig.kin.forward(q)[:3, :3].T
        np.testing.assert_allclose([dR[2, 1], dR[0, 2], dR[1, 0]], J[3:, k], atol=1e-7)


def test_ik_reaches_1um_within_limits(rig):
    rng = np.random.default_rng(3)
    home = np.array(rig.spec.home)
    moving = [rig.spec.joint_names.index(j) for j in rig.spec.ik_joints]
    for q in _random_q(rig, rng, 20):
        q_true = home.copy()
        q_true[moving] = q[moving]
        target = rig.kin.tip(q_true)[0]
        result = rig.kin.solve_ik(target, home, joints=rig.spec.ik_joints)
        assert np.linalg.norm(rig.kin.tip(result.q)[0] - target) < 1e-6
        assert result.position_error < 1e-9
        assert np.all(result.q >= rig.kin.lower) and np.all(result.q <= rig.kin.upper)


def test_ik_with_direction_on_sher():
    rig = make_rig("sher", "needle")
    q_true = np.array([0.004, -0.003, 0.002, 0.4, 0.2])
    p, z = rig.kin.tip(q_true)
    result = rig.kin.solve_ik(p, np.zeros(5), direction=z)
    p2, z2 = rig.kin.tip(result.q)
    assert np.linalg.norm(p2 - p) < 1e-9 and np.linalg.norm(z2 - z) < 1e-9


def test_unreachable_target_says_how_far():
    rig = make_rig("sher", "iioct_probe")
    target = rig.kin.tip(np.zeros(5))[0] + [0.0, 0.0, 0.030]         # 5 mm past z travel
    with pytest.raises(UnreachableTargetError, match=r"5000\.\d+ µm off"):
        rig.kin.solve_ik(target, np.zeros(5), joints=("x", "y", "z"))


def test_bad_inputs_raise_sim_errors():
    rig = make_rig("rcm4dof")
    with pytest.raises(SimError, match="expected shape"):
        rig.kin.forward(np.zeros(3))
    with pytest.raises(SimError, match="expected names"):
        rig.kin.solve_ik(np.zeros(3), np.zeros(4), joints=("x",))


def test_rcm_tool_axis_passes_through_rcm():
    """Over 1000 random configurations the tip site's z line passes within 1e-9 m of the RCM."""
    rig = make_rig("rcm4dof", "iioct_probe", T_PLACED)
    rcm = T_PLACED[:3, 3]
    data = mujoco.MjData(rig.model)
    for q in _random_q(rig, np.random.default_rng(4), 1000):
        data.qpos[rig.qpos_adr] = q
        mujoco.mj_kinematics(rig.model, data)
        site = data.site(rig.tip_site)
        z = site.xmat.reshape(3, 3)[:, 2]
        assert np.linalg.norm(np.cross(rcm - site.xpos, z)) < 1e-9


def test_rcm_tool_mount_axis_passes_through_rcm_with_needle():
    """The needle sits off the axis, but the tool (mount) axis still meets the RCM."""
    rig = make_rig("rcm4dof", "needle", T_PLACED)
    data = mujoco.MjData(rig.model)
    for q in _random_q(rig, np.random.default_rng(5), 200):
        data.qpos[rig.qpos_adr] = q
        mujoco.mj_kinematics(rig.model, data)
        site = data.site("tool_mount")
        z = site.xmat.reshape(3, 3)[:, 2]
        assert np.linalg.norm(np.cross(T_PLACED[:3, 3] - site.xpos, z)) < 1e-9


_RCM = make_rig("rcm4dof", "iioct_probe")


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(0.008, 0.03))
def test_rcm_ik_round_trip(pitch, yaw, insertion):
    """A tip position >= 3 mm past the RCM is found again by IK from home (roll free); at the
    RCM itself (insertion 5 mm with the probe) the angles are undetermined."""
    q = np.array([pitch, yaw, insertion, 0.0])
    target = _RCM.kin.tip(q)[0]
    result = _RCM.kin.solve_ik(target, np.array(_RCM.spec.home), joints=_RCM.spec.ik_joints)
    assert result.position_error < 1e-9
    np.testing.assert_allclose(result.q, q, atol=1e-7)
