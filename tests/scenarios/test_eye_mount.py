"""The closed-sky eye as a body in registration runs (sim.eye_body through the scenario keys):
a misplaced RCM turns the porcine eye through the trocar and smears the iiOCT cloud; with the
RCM in place the eye stays put; physiological motion smears the cloud by its own size; a
misplaced RCM without physics is refused."""

from types import SimpleNamespace

import numpy as np
import pytest

from scenarios.errors import ScenarioError
from scenarios.overrides import apply_sets
from scenarios.registration.acquire import Acquirer
from scenarios.registration.evaluation import reach_positions
from scenarios.registration.runner import run
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES
from sim.errors import SimError

PORCINE = REGISTRATION_FILES / "porcine_T2_S3.toml"
# a short run: the T2 S3 path acquired on its own (16 s of robot time), judged on its own cloud
QUICK = ['trajectory.source="acquired"', 'evaluation.reference="trajectory"',
         "oct.grid=[256, 64]"]


def _runs(offset_mm, seeds, world="realistic"):
    acq, out = Acquirer(), []
    for seed in seeds:
        scn = apply_sets(load(PORCINE), QUICK + [f'world="{world}"', f"seed={seed}",
                                                 f"robot.rcm_offset_mm={offset_mm}"])
        out.append(run(scn, acq).figures)
    return out


@pytest.mark.slow
def test_a_misplaced_rcm_turns_the_eye_and_smears_the_cloud_in_proportion():
    """Outward (world +z) off the sclerotomy by 0.5 and 1 mm: the trocar turns the eye by
    degrees and smears the iiOCT cloud about the eye's mean pose by tens of µm, twice as much
    at twice the offset (small rotations: linear); in place, the eye stays put. (What the smear
    does to the true TRE is the fault study's question, over seeds: docs/notes.md.)"""
    placed, half, misplaced = (_runs(f"[0, 0, {z}]", seeds=(0,))[0] for z in (0, 0.5, 1))
    assert placed["eye_rotation_max_deg"] < 0.01
    assert placed["eye_motion_rms_um"] < 0.1
    assert misplaced["eye_rotation_max_deg"] > 1.0
    assert misplaced["eye_motion_rms_um"] > 20.0
    assert misplaced["rcm_deviation_max_um"] > 500.0
    assert misplaced["eye_motion_rms_um"] / half["eye_motion_rms_um"] == pytest.approx(2.0,
                                                                                    rel=0.1)
    assert misplaced["eye_rotation_max_deg"] / half["eye_rotation_max_deg"] == pytest.approx(
        2.0, rel=0.1)
    assert placed["tre_reach_um"] == pytest.approx(placed["tre_um"], abs=0.5)
    assert misplaced["tre_reach_um"] != pytest.approx(misplaced["tre_um"], abs=1.0)


def _scan(poses, hits):
    """A stand-in for sim.scan.IioctScan with the eye poses and exact hits of its records."""
    motion = SimpleNamespace(truth=SimpleNamespace(eye_poses=poses))
    mscan = SimpleNamespace(truth=SimpleNamespace(points=hits, distance=np.ones(len(hits))))
    return SimpleNamespace(motion=motion, mscan=mscan)


def test_reach_positions_carry_each_point_to_the_pose_where_the_fibre_passed_it():
    """Records along x, the eye turned about y by an angle that grows with x: a point is
    carried from the mean pose to the pose of the record whose hit is nearest to it; a fixed
    eye (no poses) leaves the points where they are."""
    x = np.linspace(-5e-3, 5e-3, 11)
    hits = np.column_stack([x, np.zeros(11), np.full(11, -12e-3)])
    poses = np.stack([_rot_y(0.01 * k) for k in range(-5, 6)])
    points = np.array([[-4.9e-3, 0.0, -12e-3], [2.1e-3, 1e-4, -12e-3]])
    got = reach_positions(_scan(poses, hits), np.eye(4), points)
    want = [poses[0][:3, :3] @ points[0], poses[7][:3, :3] @ points[1]]
    np.testing.assert_allclose(got, want, atol=1e-15)
    np.testing.assert_array_equal(reach_positions(_scan(None, hits), np.eye(4), points), points)


def _rot_y(angle):
    T = np.eye(4)
    c, s = np.cos(angle), np.sin(angle)
    T[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return T


@pytest.mark.slow
def test_physiological_motion_smears_the_cloud_by_its_rms():
    """in_vivo: 10 µm heartbeat and 20 µm breathing peaks along the visual axis; over the 16 s
    scan the cloud's smear against the eye's mean pose is their RMS, sqrt(10² + 20²) / sqrt(2)
    = 15.8 µm (plus the trocar's small part)."""
    f = _runs("[0, 0, 0]", seeds=(0,), world="in_vivo")[0]
    assert f["eye_motion_rms_um"] == pytest.approx(np.hypot(10.0, 20.0) / np.sqrt(2), rel=0.2)
    assert f["eye_rotation_max_deg"] < 0.1


def test_a_misplaced_rcm_needs_physics_and_a_mobile_eye_or_the_rcm_robot():
    scn = apply_sets(load(PORCINE), QUICK + ['robot.mode="kinematic"',
                                             "robot.rcm_offset_mm=[0, 0, 1]"])
    with pytest.raises((ScenarioError, SimError), match="physics"):
        run(scn)
    sher = load(REGISTRATION_FILES / "model_eye_T2_S3.toml")
    with pytest.raises(ScenarioError, match="rcm4dof"):
        run(apply_sets(sher, ["robot.rcm_offset_mm=[0, 0, 1]"]))
