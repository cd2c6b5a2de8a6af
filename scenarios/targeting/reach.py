"""The robot reaching each aim from home through its pre-position, on its encoders and nominal
model (the drawn robot error of the scan: the same robot), in MuJoCo.

- SHER (open sky): seed 001's servo law (``sim.servo.servo_to``) to the pre-position, then to
  the aim, held ``settle`` there;
- the RCM robot (closed sky): the straight path home -> pre-position -> aim under its position
  servos (``sim.motion.drive``), the mobile eye turning under the trocar as in the scan.

The tip's exact path (``Reach.positions``) is kept for the evaluation, carried to the eye's
rest pose (``sim.scan.at_rest``) so it is judged against the eye where the scene holds it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.motion import drive
from sim.scan import at_rest
from sim.servo import servo_to


@dataclass(frozen=True)
class Reach:
    """One site's approach, exact: positions, directions (T, 3) of the tip [m] in the eye's
    rest frame (world), the last one where the robot stopped; measured (3,): where the robot
    believes it stopped (encoders through its nominal model) [m]; duration [s]."""

    positions: np.ndarray
    directions: np.ndarray
    measured: np.ndarray
    duration: float


def reach(scene, aim: np.ndarray, pre: np.ndarray, spec, rng: np.random.Generator,
          mode: str, robot_error=None, eye_motion=None) -> Reach:
    """Reach ``aim`` (3,) [m] via ``pre`` (3,) from home with the scene's robot; spec: the
    run's ``specs.TargetingSpec``; mode: the RCM robot's "physics" | "kinematic"."""
    if scene.rcm_world is None:
        return _servo(scene, aim, pre, spec, rng, robot_error)
    return _driven(scene, aim, pre, spec, rng, mode, robot_error, eye_motion)


def _servo(scene, aim, pre, spec, rng, robot_error) -> Reach:
    options = dict(gain=spec.servo_gain, tolerance=spec.servo_tolerance,
                   max_speed=spec.speed, robot_error=robot_error)
    first = servo_to(scene.rig, pre, rng, settle=0.0, **options)
    last = servo_to(scene.rig, aim, rng, q0=first.q_motor, settle=spec.settle, **options)
    positions = np.vstack([first.track[0], last.track[0]])
    directions = np.vstack([first.track[1], last.track[1]])
    return Reach(positions, directions, last.position, first.time + last.time + spec.settle)


def _driven(scene, aim, pre, spec, rng, mode, robot_error, eye_motion) -> Reach:
    rig = scene.rig
    kin = None if robot_error is None else robot_error.kin
    home = rig.measured_tip(np.array([rig.spec.home], dtype=float), kin)[0][0]
    path = drive(rig, np.vstack([home, pre, aim]), rng, mode=mode, speed=spec.speed,
                 rate=spec.record_rate,
                 robot_error=robot_error, eye_motion=eye_motion)
    positions, directions = at_rest(scene, path.truth)
    return Reach(positions, directions, path.positions[-1], float(path.times[-1]))
