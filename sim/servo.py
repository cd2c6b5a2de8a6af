"""Seed 001's Cartesian controller in physics (``servo_to``): q_dot = gain J+ (x_d - x) on the
IK joints from the encoders' view of the tip, until it is within tolerance, then settled; the
exact tip after settling is kept apart as ground truth."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .errors import MotionError
from .frames import as_vector
from .robots.base import Rig
from .robots.error import DrawnRobotError

_RANK_DET = 1e-6           # least_norm: J J^T nearer singular than this takes the SVD


@dataclass(frozen=True)
class ServoResult:
    """End of a ``servo_to`` run: q (n,) true (link) and q_read (n,) encoder joint positions after
    settling; position (3,) the measured tip when the loop stopped and its distance ``error``
    [m] to the target; truth_position (3,) the exact tip after settling and truth_error [m];
    time [s] when the loop stopped; iterations of the control loop; track: the exact tip's
    positions and directions (K, 3) each at every control iteration and after settling (the
    path the instrument really took: its clearance is judged on it); q_motor (n,) the motor
    positions after settling (where a following move starts)."""

    q: np.ndarray
    q_read: np.ndarray
    position: np.ndarray
    error: float
    truth_position: np.ndarray
    truth_error: float
    time: float
    iterations: int
    track: tuple[np.ndarray, np.ndarray] | None = None
    q_motor: np.ndarray | None = None


def servo_to(rig: Rig, target, rng: np.random.Generator, q0=None, gain: float = 2.0,
             tolerance: float = 1e-6, control_rate: float = 500.0, max_speed: float = 5e-3,
             timeout: float = 30.0, settle: float = 0.05,
             robot_error: DrawnRobotError | None = None) -> ServoResult:
    """Seed 001's controller in physics: q_dot = gain J+ (x_d - x) [gain 1/s] on the IK joints
    (SHER: the stages), x from the encoders, until |x_d - x| < tolerance [m]; the tip speed is
    capped at max_speed [m/s]; the servos integrate q_dot at ``control_rate`` [Hz].
    ``robot_error``: x and J from its nominal model; the link positions (its backlash starts
    centred at q0) make the truth."""
    check_positive(gain=gain, tolerance=tolerance, control_rate=control_rate,
                    max_speed=max_speed, timeout=timeout)
    if not settle >= 0:
        raise MotionError(f"settle: expected a time >= 0 [s], got {settle!r}")
    x_d = as_vector(target, "target", MotionError)
    cols = np.array([rig.spec.joint_names.index(j) for j in rig.spec.ik_joints])
    kin = rig.kin if robot_error is None else robot_error.kin
    model, data, motor = rig.model, mujoco.MjData(rig.model), []
    q_cmd = np.array(rig.spec.home if q0 is None else q0, dtype=float)
    data.qpos[rig.qpos_adr] = q_cmd
    data.ctrl[rig.actuator_ids] = q_cmd
    substeps = max(1, int(round(1.0 / (control_rate * model.opt.timestep))))
    period, R, lead = substeps * model.opt.timestep, rig.T_world_base[:3, :3], rig.servo_lead
    for it in range(int(np.ceil(timeout / period)) + 1):
        motor.append(data.qpos[rig.qpos_adr].copy())
        q_read = _read(rig, robot_error, motor[-1], rng)
        x = rig.measured_position(q_read, kin)
        error = x_d - x
        if np.linalg.norm(error) < tolerance:
            break
        step = gain * error
        step *= min(1.0, max_speed / np.linalg.norm(step))
        q_dot = np.zeros_like(q_cmd)
        q_dot[cols] = least_norm(R @ kin.jacobian(q_read)[:3, cols], step)  # eq. 2: J+ e
        q_cmd = kin.clip(q_cmd + q_dot * period)
        data.ctrl[rig.actuator_ids] = q_cmd + lead * q_dot
        mujoco.mj_step(model, data, substeps)
    else:
        raise MotionError(f"servo_to: did not reach the target within {timeout} s; the tip "
                          f"is still {np.linalg.norm(error) * 1e6:.2f} µm off")
    return _settle(rig, data, rng, q_cmd, (x, x_d, it), settle, (robot_error, motor))


def least_norm(J: np.ndarray, e: np.ndarray) -> np.ndarray:
    """J+ e for a (3, k) Jacobian J, k >= 3: J^T (J J^T)^-1 e, the 3 x 3 system solved by
    Cramer's rule, while J has full row rank (|det J J^T| > _RANK_DET (trace / 3)^3), else
    numpy's SVD pseudo-inverse. The same vector; in a control loop of small arrays the closed
    form is several times cheaper than pinv's SVD."""
    (a, b, c), (_, d, f), (_, _, g) = (J @ J.T).tolist()     # symmetric: a b c / b d f / c f g
    co = (d * g - f * f, c * f - b * g, b * f - c * d)        # first row of the adjugate
    det = a * co[0] + b * co[1] + c * co[2]
    scale = (a + d + g) / 3.0
    if not (scale > 0 and abs(det) > _RANK_DET * scale ** 3):
        return np.linalg.pinv(J) @ e
    x, y, z = e.tolist()
    adj = (co, (co[1], a * g - c * c, b * c - a * f), (co[2], b * c - a * f, a * d - b * b))
    w = [(r[0] * x + r[1] * y + r[2] * z) / det for r in adj]
    return J.T @ np.array(w)


def _settle(rig, data, rng, q_cmd, stop, settle, error) -> ServoResult:
    """Hold the last setpoint for ``settle`` [s]; stop = (measured tip, target, iterations);
    error = (robot error or None, the motor positions of the control iterations)."""
    (x, x_d, iterations), t_stop, (err, motor) = stop, float(data.time), error
    data.ctrl[rig.actuator_ids] = q_cmd
    mujoco.mj_step(rig.model, data, max(1, int(round(settle / rig.model.opt.timestep))))
    q = data.qpos[rig.qpos_adr].copy()
    links = np.vstack(motor + [q]) if err is None else err.links(rig, np.vstack(motor + [q]))
    track = rig.true_tip(mujoco.MjData(rig.model), links)
    truth = track[0][-1]
    return ServoResult(links[-1], _read(rig, err, q, rng), x,
                       float(np.linalg.norm(x_d - x)), truth,
                       float(np.linalg.norm(x_d - truth)), t_stop, iterations, track, q)


def _read(rig: Rig, err: DrawnRobotError | None, q_motor: np.ndarray, rng) -> np.ndarray:
    """Encoder readings of motor positions: the robot's encoders or the error's."""
    return rig.read_encoders(q_motor, rng) if err is None else err.read(q_motor, rng)


def check_positive(**values) -> None:
    """Raise MotionError unless every value is a finite number > 0 (speeds, rates, gains)."""
    for name, value in values.items():
        if not (isinstance(value, (int, float, np.number)) and np.isfinite(value)
                and value > 0):
            raise MotionError(f"{name}: expected a finite value > 0, got {value!r}")
