"""Robot and instrument assets: compile, step, names, limits, servos (Menagerie-style)."""

import mujoco
import numpy as np
import pytest

from sim.errors import UnknownNameError
from sim.robots import (INSTRUMENTS, ROBOTS, compose, make_rig, rcm4dof, read_encoders,
                        robot_spec, sher)
from sim.robots.base import Encoder

COMBOS = [(r, i) for r in sorted(ROBOTS) for i in sorted(INSTRUMENTS)]


def _compile(root) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def _models():
    yield from ((f"{n}/scene.xml", lambda n=n: mujoco.MjModel.from_xml_path(str(s.scene)))
                for n, s in sorted(ROBOTS.items()))
    yield from ((f"{r}+{i}", lambda r=r, i=i: _compile(compose(ROBOTS[r], i).mjcf_model))
                for r, i in COMBOS)


@pytest.mark.parametrize("label,build", list(_models()), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_compiles_and_steps_under_random_control(label, build):
    model = build()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    lo, hi = model.actuator_ctrlrange.T
    for _ in range(20):                                   # 20 x 50 ms = 1 s of sim time
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data, int(round(0.05 / model.opt.timestep)))
    assert [w.number for w in data.warning] == [0] * len(data.warning), label
    assert np.all(np.isfinite(data.qpos))
    assert data.time == pytest.approx(1.0)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_joints_actuators_and_mount(name):
    spec = robot_spec(name)
    model = mujoco.MjModel.from_xml_path(str(spec.asset))
    kinds = {"sher": "SSSHH", "rcm4dof": "HHSH"}[name]
    for joint, actuator, kind in zip(spec.joint_names, spec.actuator_names, kinds):
        j, a = model.joint(joint), model.actuator(actuator)
        expected = mujoco.mjtJoint.mjJNT_SLIDE if kind == "S" else mujoco.mjtJoint.mjJNT_HINGE
        assert j.type[0] == expected and j.limited[0]
        assert a.trntype[0] == mujoco.mjtTrn.mjTRN_JOINT and a.trnid[0] == j.id
        np.testing.assert_allclose(a.ctrlrange, j.range)
        assert a.biasprm[1] == -a.gainprm[0] and a.biasprm[2] < 0     # position servo, kv > 0
    assert model.njnt == len(spec.joint_names) and model.nu == len(spec.actuator_names)
    assert model.site("tool_mount").id >= 0
    assert np.all(np.asarray(spec.home) >= model.jnt_range[:, 0])
    assert np.all(np.asarray(spec.home) <= model.jnt_range[:, 1])


def test_sher_stage_encoders_are_1um():
    assert sher.STAGE_ENCODER_RESOLUTION == 1e-6
    assert all(e.resolution == 1e-6 for e in sher.SPEC.encoders[:3])


@pytest.mark.parametrize("robot,instrument", COMBOS)
def test_instrument_attached_with_prefixed_tip(robot, instrument):
    comp = compose(ROBOTS[robot], instrument)
    assert comp.tip_site == f"{instrument}/tip"
    model = _compile(comp.mjcf_model)
    tool = [g for g in range(model.ngeom)
            if model.body(model.geom_bodyid[g]).name.startswith(instrument + "/")]
    assert tool and all(model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0
                        and model.geom_group[g] == 3 for g in tool)


def _tip_in_mount(instrument):
    """Tip position (3,) and z-axis (3,) in the tool_mount frame, from MuJoCo."""
    model = _compile(compose(sher.SPEC, instrument).mjcf_model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    R = data.site("tool_mount").xmat.reshape(3, 3)
    tip = data.site(f"{instrument}/tip")
    return R.T @ (tip.xpos - data.site("tool_mount").xpos), R.T @ tip.xmat.reshape(3, 3)[:, 2]


def test_probe_tip_on_tool_axis_and_needle_offset():
    p, z = _tip_in_mount("iioct_probe")
    np.testing.assert_allclose(p[:2], 0.0, atol=1e-12)
    assert 0.02 <= p[2] <= 0.06
    np.testing.assert_allclose(z, [0, 0, 1], atol=1e-12)
    p, z = _tip_in_mount("needle")
    assert 1e-3 <= np.linalg.norm(p[:2]) <= 10e-3                  # off the tool axis
    np.testing.assert_allclose(z, [0, 0, 1], atol=1e-12)


def test_needle_is_80um_and_probe_half_mm():
    for instrument, diameter in [("needle", 80e-6), ("iioct_probe", 0.5e-3)]:
        model = mujoco.MjModel.from_xml_path(str(INSTRUMENTS[instrument]))
        assert 2 * model.geom("shaft").size[0] == pytest.approx(diameter)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_servos_settle_without_oscillation(name):
    rig = make_rig(name)
    data = mujoco.MjData(rig.model)
    data.qpos[rig.qpos_adr] = rig.spec.home
    kinds = rig.model.jnt_type[[rig.model.joint(n).id for n in rig.spec.joint_names]]
    target = np.array(rig.spec.home) + np.where(kinds == mujoco.mjtJoint.mjJNT_SLIDE, 1e-3, 0.05)
    data.ctrl[rig.actuator_ids] = target
    trace = []
    for _ in range(200):                                              # 0.2 s
        mujoco.mj_step(rig.model, data)
        trace.append(data.qpos[rig.qpos_adr] - target)
    trace = np.array(trace) / (target - np.array(rig.spec.home))
    assert np.all(trace.max(axis=0) < 0.02)                           # < 2 % overshoot
    assert np.all(np.abs(trace[-1]) < 1e-4)


def test_unknown_names_list_choices():
    with pytest.raises(UnknownNameError, match="rcm4dof"):
        robot_spec("meca500")
    with pytest.raises(UnknownNameError, match="iioct_probe"):
        compose(sher.SPEC, "forceps")


def test_rcm_base_pose_and_placement():
    rcm, direction = np.array([0.01, -0.02, 0.03]), np.array([0.2, -0.3, -1.0])
    T = rcm4dof.base_pose(rcm, direction)
    np.testing.assert_allclose(T[:3, 3], rcm)
    np.testing.assert_allclose(T[:3, 2], direction / np.linalg.norm(direction))
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) == pytest.approx(1.0)
    model = _compile(rcm4dof.load("iioct_probe", T).mjcf_model)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    np.testing.assert_allclose(data.site("rcm").xpos, rcm, atol=1e-12)
    np.testing.assert_allclose(rcm4dof.base_pose(rcm, [1.0, 0, 0])[:3, 2], [1, 0, 0])


def test_encoder_quantisation_and_noise():
    rng = np.random.default_rng(0)
    q = rng.uniform(-0.01, 0.01, (1000, 2))
    read = read_encoders(q, (Encoder(1e-6), Encoder(0.0, 1e-6)), rng)
    np.testing.assert_allclose(read[:, 0] / 1e-6, np.round(q[:, 0] / 1e-6), atol=1e-6)
    assert 0.8e-6 < np.std(read[:, 1] - q[:, 1]) < 1.2e-6
