"""sim's errors: one module defines them, old import paths still work, bad settings at the
public entry points raise a SimError saying what was expected and what was given."""

import ast
import dataclasses
from pathlib import Path

import numpy as np
import pytest

import sim.errors as errors
from sim import motion, servo
from sim.calibration.board import TargetBoardSpec
from sim.calibration.retina import RetinaPatchSpec
from sim.calibration.scene import build_calibration_scene
from sim.eye import model_eye
from sim.frames import as_transform
from sim.iioct import IioctSpec
from sim.oct import ScannerSpec, cast_beams, replace, scanner_for_eye
from sim.robots import make_rig
from sim.scene import build_scene
from sim.trajectories import pattern, plan

SIM = Path(__file__).resolve().parents[2] / "sim"
ONH = (4.0e-3, 0.3e-3)


def _modules():
    return [(p, ast.parse(p.read_text())) for p in sorted(SIM.rglob("*.py"))]


def test_exceptions_are_defined_in_sim_errors_only():
    outside = [f"{p.relative_to(SIM)}:{node.name}" for p, tree in _modules()
               if p.name != "errors.py" for node in ast.walk(tree)
               if isinstance(node, ast.ClassDef)
               and any(getattr(b, "id", "").endswith(("Error", "Exception")) for b in node.bases)]
    assert outside == []


def test_sim_raises_no_bare_value_or_type_error():
    bare = [f"{p.relative_to(SIM)}:{node.lineno}" for p, tree in _modules()
            for node in ast.walk(tree) if isinstance(node, ast.Raise) and node.exc is not None
            and getattr(getattr(node.exc, "func", node.exc), "id", "") in
            ("ValueError", "TypeError", "KeyError", "Exception")]
    assert bare == []


def test_old_import_paths_name_the_same_classes():
    from sim.kinematics import UnreachableTargetError
    from sim.oct import OctError
    from sim.oct.spec import OctError as SpecOctError
    assert motion.MotionError is errors.MotionError
    assert UnreachableTargetError is errors.UnreachableTargetError
    assert OctError is SpecOctError is errors.OctError
    for cls in (errors.UnknownNameError, errors.ConfigurationError, errors.MotionError,
                errors.UnreachableTargetError, errors.OctError):
        assert issubclass(cls, errors.SimError)
    assert issubclass(errors.ConfigurationError, ValueError)


def test_as_transform_checks_a_rigid_transform_and_copies_it():
    T = np.eye(4)
    T[:3, 3] = [1.0, 2.0, 3.0]
    out = as_transform(T, "T_a_b")
    assert out is not T and np.array_equal(out, T) and out.dtype == np.float64
    with pytest.raises(errors.ConfigurationError, match=r"T_a_b: expected a finite \(4, 4\)"):
        as_transform(np.eye(3), "T_a_b")
    with pytest.raises(errors.ConfigurationError, match="T_a_b: expected a rigid transform"):
        as_transform(np.diag([1.0, 1.0, -1.0, 1.0]), "T_a_b")
    skewed = np.eye(4)
    skewed[3, 0] = 1.0
    with pytest.raises(errors.OctError, match="last row 0 0 0 1"):
        as_transform(skewed, "T_a_b", errors.OctError)


def test_trajectory_settings():
    with pytest.raises(errors.ConfigurationError, match=r"spacing: expected in \(0, 2e-3\]"):
        pattern("T1", 0.0, ONH)
    with pytest.raises(errors.ConfigurationError, match=r"onh_xy: expected a finite \(2,\)"):
        pattern("T2", 300e-6, (1.0, 2.0, 3.0))
    p = pattern("T1", 300e-6, ONH)
    with pytest.raises(errors.ConfigurationError, match="pattern: expected lateral positions "
                                                        "inside the eye"):
        plan(p, dataclasses.replace(model_eye(), radius=5e-3), np.eye(4))
    with pytest.raises(errors.ConfigurationError, match="T_world_eye"):
        plan(p, model_eye(), np.zeros((4, 4)))
    with pytest.raises(errors.ConfigurationError, match="standoff: expected >= the instrument's "
                                                        "safety margin 0.615 mm.*got 0.100 mm"):
        plan(p, model_eye(), np.eye(4), standoff=0.1e-3)
    with pytest.raises(errors.ConfigurationError, match="safety_margin: expected a finite"):
        plan(p, model_eye(), np.eye(4), safety_margin=-1.0)


def test_scene_and_robot_settings():
    with pytest.raises(errors.ConfigurationError, match="T_world_eye: expected a rigid"):
        build_scene(model_eye(), "sher", T_world_eye=2 * np.eye(4))
    with pytest.raises(errors.ConfigurationError, match="T_world_base: expected a finite"):
        make_rig("sher", T_world_base=np.eye(3))


def test_oct_settings():
    with pytest.raises(errors.OctError, match=r"expected ScannerSpec fields from .*\['snr'\]"):
        scanner_for_eye(model_eye(), False, snr=30.0)
    with pytest.raises(errors.OctError, match=r"got \['T_world_scanner'\]"):
        scanner_for_eye(model_eye(), False, T_world_scanner=np.eye(4))
    with pytest.raises(errors.OctError, match=r"got \['n_fats'\]"):
        replace(ScannerSpec(), n_fats=64)
    with pytest.raises(errors.OctError, match="normals: expected one of"):
        cast_beams(None, ScannerSpec(), normals="phong")
    with pytest.raises(errors.OctError, match=r"calibration_scanner: .*got \['snr'\]"):
        build_calibration_scene("board", snr=30.0)


@pytest.mark.parametrize("field, value, expected", [
    ("n_pixels", 0, "an integer >= 1"), ("pixel_size", -1e-6, "> 0 m"),
    ("medium_index", 0.9, "a refractive index >= 1"),
    ("detection_amplitude", 1.5, r"in \(0, 1\]"), ("threshold", 300, "a uint8 level")])
def test_iioct_settings(field, value, expected):
    with pytest.raises(errors.ConfigurationError, match=f"{field}: expected {expected}"):
        IioctSpec(**{field: value})


def test_fixture_settings():
    with pytest.raises(errors.ConfigurationError, match="segments: expected a multiple of 8"):
        TargetBoardSpec(segments=12)
    with pytest.raises(errors.ConfigurationError, match="n_tissue: expected a refractive"):
        RetinaPatchSpec(n_tissue=0.5)


def test_motion_settings():
    rig = make_rig("sher", "needle")
    tip = rig.kin.tip(np.zeros(5))[0]
    rng = np.random.default_rng(0)
    with pytest.raises(errors.MotionError, match="rate: expected a finite value > 0, got 0"):
        motion.drive(rig, [tip, tip + 1e-3], rng, rate=0.0)
    with pytest.raises(errors.MotionError, match="control_rate: expected a finite value > 0"):
        servo.servo_to(rig, tip, rng, control_rate=-1.0)
    with pytest.raises(errors.MotionError, match=r"target: expected a finite \(3,\)"):
        servo.servo_to(rig, tip[:2], rng)
