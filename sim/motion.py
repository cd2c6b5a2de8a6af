"""Tip paths executed by a robot, with the tip pose sampled at the iiOCT rate (``drive``).

A path is a polyline of tip waypoints (N, 3) [m] in the world frame, run at a constant speed.
IK (pinocchio, warm-started along the path) turns tip positions into joint targets; then

- physics mode: MuJoCo integrates the robot under its position servos. The setpoint of each
  servo is the joint path interpolated linearly between IK knots (a sample every KNOT_SPACING
  and the waypoints where the path has turned by KNOT_TURN since the last, ``knot_times``)
  and read ``kv / kp`` seconds ahead: velocity feed-forward through the position setpoint,
  which cancels the servo's ramp lag. The controls of a whole chunk of steps are computed at
  once and run by ``mujoco.rollout`` (no Python per physics step).
- kinematic mode: the joints are set to the IK solutions at the sample times (no dynamics).

Either way the rig sees the tip as a real one would: encoder readings (noise, quantisation) of
the joint positions, through pinocchio FK. The exact simulator pose (MuJoCo's tip site) is
kept apart as ground truth. With a ``robot_error`` (``sim.robots.error``) IK and FK use its
nominal model, the encoders read the motor side and the truth is MuJoCo's tip at the link
positions (backlash, compliance); without one, motor = link and the model is exact. Seed 001's
Cartesian controller is in ``sim.servo``.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from .errors import MotionError, SimError, UnreachableTargetError
from .eye_body import EyeMotion
from .kinematics import Kinematics
from .robots.base import Rig
from .robots.error import DrawnRobotError
from .servo import check_positive

DEFAULT_SPEED = 2e-3        # [m/s] tip speed of the iiOCT scans (seed 000)
DEFAULT_RATE = 50.0         # [Hz] iiOCT A-scan rate of GEYEDANCE (seed 000)
MODES = ("physics", "kinematic")
KNOT_SPACING = 0.2e-3       # [m] of path between IK knots of the physics-mode setpoint
KNOT_TURN = np.radians(2.0)  # [rad] of path turning between IK knots at most (chord bow bound)
_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS


@dataclass(frozen=True)
class TipTrack:
    """Tip poses at the sample times: positions (T, 3) [m], directions (T, 3) (unit +z of the
    tip frame), both in the world frame, and joint positions (T, n) [m | rad]; eye_poses
    (T, 4, 4) T_world_eye of a mobile eye (None: the eye is static)."""

    positions: np.ndarray
    directions: np.ndarray
    joint_positions: np.ndarray
    eye_poses: np.ndarray | None = None


@dataclass(frozen=True)
class DrivenPath:
    """A path driven by a rig, sampled: times (T,) [s]; positions, directions (T, 3) and
    joint_positions (T, n) as the rig measures them (encoder readings through FK); commanded
    (T, 3) tip positions of the path at those times; truth, the exact simulator poses; mode,
    "physics" | "kinematic"."""

    times: np.ndarray
    positions: np.ndarray
    directions: np.ndarray
    joint_positions: np.ndarray
    commanded: np.ndarray
    truth: TipTrack
    mode: str


@dataclass(frozen=True)
class TimedPath:
    """A polyline run at constant ``speed`` [m/s]: waypoints (N, 3) [m], their arrival times
    (N,) [s]; ``duration`` [s] is the last."""

    waypoints: np.ndarray
    times: np.ndarray
    speed: float

    @property
    def duration(self) -> float:
        return float(self.times[-1])

    def at(self, t: np.ndarray) -> np.ndarray:
        """Tip positions (T, 3) [m] at times t (T,) [s], held at the ends."""
        t = np.asarray(t, dtype=float)
        return np.column_stack([np.interp(t, self.times, self.waypoints[:, k])
                                for k in range(3)])


def timed_path(waypoints, speed: float = DEFAULT_SPEED) -> TimedPath:
    """The waypoints (N >= 2, 3) [m] at constant speed [m/s]; repeated points are dropped."""
    w = np.asarray(waypoints, dtype=float)
    if w.ndim != 2 or w.shape[1] != 3 or not np.all(np.isfinite(w)):
        raise MotionError(f"waypoints: expected a finite (N, 3) array [m], got shape {w.shape}")
    check_positive(speed=speed)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) > 0])
    w = w[keep]
    if len(w) < 2:
        raise MotionError("waypoints: expected at least two distinct points, got "
                          f"{len(w)}")
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))])
    return TimedPath(w, s / speed, float(speed))


def drive(rig: Rig, waypoints, rng: np.random.Generator, mode: str = "physics",
          speed: float = DEFAULT_SPEED, rate: float = DEFAULT_RATE,
          robot_error: DrawnRobotError | None = None,
          eye_motion: EyeMotion | None = None) -> DrivenPath:
    """Drive the tip of ``rig`` along waypoints (N, 3) [m] (world) at ``speed`` [m/s] in
    ``mode`` (one of MODES) and sample its pose at ``rate`` [Hz]; ``rng`` draws the encoder
    noise; ``robot_error`` (drawn once per rig, ``RobotError.draw``) None = an exact robot;
    ``eye_motion``: the scene's mobile eye and its motion (None: a static eye)."""
    if mode not in MODES:
        raise MotionError(f"mode: expected one of {MODES}, got {mode!r}")
    check_positive(rate=rate)
    path = timed_path(waypoints, speed)
    dt = rig.model.opt.timestep
    count = int(np.floor(path.duration * rate + 1e-9)) + 1       # samples up to the end
    steps = np.round(np.arange(count) / (rate * dt)).astype(int)
    times = steps * dt
    kin = None if robot_error is None else robot_error.kin
    if mode == "kinematic":
        eye = None if eye_motion is None else eye_motion.kinematic_poses(times)
        q_motor = solve_path(rig, path.at(times), times, kin=kin)
    else:
        q_motor, eye = _simulate(rig, path, times, steps, kin=kin, eye_motion=eye_motion)
    return _driven(rig, path, times, q_motor, rng, mode, robot_error, eye)


def solve_path(rig: Rig, positions: np.ndarray, times: np.ndarray,
               q0: np.ndarray | None = None, kin: Kinematics | None = None) -> np.ndarray:
    """IK (rig.spec.ik_joints) of world tip positions (K, 3) [m] along a path at times (K,)
    on ``kin`` (default rig.kin); each solve starts from the previous solutions extrapolated.
    Returns q (K, n)."""
    return PathIK(rig, positions, times, q0, kin).through(len(times) - 1)


class PathIK:
    """``solve_path`` solved in order on demand: ``through(k)`` extends the solutions to index
    k, so a caller can consume them while later ones are still to come (the same solutions,
    bit for bit, as one call)."""

    def __init__(self, rig: Rig, positions: np.ndarray, times: np.ndarray,
                 q0: np.ndarray | None = None, kin: Kinematics | None = None):
        self.rig, self.kin = rig, rig.kin if kin is None else kin
        R, t = rig.T_world_base[:3, :3], rig.T_world_base[:3, 3]
        self.targets, self.times = (positions - t) @ R, times
        self.q = np.empty((len(self.targets), len(rig.spec.joint_names)))
        self.guess = np.array(rig.spec.home if q0 is None else q0, dtype=float)
        self.solved = 0

    def through(self, k: int) -> np.ndarray:
        """The solutions (k + 1, n) of indices 0..k (solved now where not yet)."""
        q, times = self.q, self.times
        for j in range(self.solved, min(k + 1, len(q))):
            if j >= 2 and times[j - 1] > times[j - 2]:
                ratio = (times[j] - times[j - 1]) / (times[j - 1] - times[j - 2])
                self.guess = q[j - 1] + ratio * (q[j - 1] - q[j - 2])
            try:
                q[j] = self.kin.solve_ik(self.targets[j], self.guess,
                                         joints=self.rig.spec.ik_joints).q
            except UnreachableTargetError as err:
                raise UnreachableTargetError(f"path at t = {times[j]:.3f} s: {err}") from None
            self.guess = q[j]
            self.solved = j + 1
        return q[:k + 1]


def knot_times(path: TimedPath, times: np.ndarray) -> np.ndarray:
    """(K,) times [s] of the servo setpoint's IK knots in physics mode: the path's ends, a sample
    time every KNOT_SPACING of path, and each waypoint where the path's accumulated turning
    crosses a multiple of KNOT_TURN (so every corner sharper than KNOT_TURN). Joint space is
    interpolated linearly in between, so the setpoint leaves the path by at most its chord's
    bow: L * turn / 8 for an arc (L = 0.2 mm, turn <= 2 deg: 0.9 µm; the caps T1/T2 follow,
    10 mm in radius, turn 1.15 deg per 0.2 mm: 0.5 µm), plus, on the RCM robot, the joint
    chord's L^2 / 8r ~0.3 µm at a 15 mm lever."""
    sample_step = float(np.median(np.diff(times))) if len(times) > 1 else 1.0
    stride = max(1, int(KNOT_SPACING / (path.speed * sample_step) + 1e-9))
    turning = np.floor(_accumulated_turn(path.waypoints) / KNOT_TURN)
    bends = path.times[1:-1][np.diff(turning)[:-1] > 0]
    return np.unique(np.concatenate([times[::stride], times[-1:], bends, path.times[[0, -1]]]))


def _accumulated_turn(waypoints: np.ndarray) -> np.ndarray:
    """(N,) turning angle [rad] of a polyline summed from its start up to each waypoint (the
    turn at waypoint k lies between segments k-1 -> k and k -> k+1)."""
    acc = np.zeros(len(waypoints))
    if len(waypoints) > 2:
        seg = np.diff(waypoints, axis=0)
        seg /= np.linalg.norm(seg, axis=1, keepdims=True)
        acc[1:-1] = np.cumsum(np.arccos(np.clip(np.einsum("ij,ij->i", seg[:-1], seg[1:]),
                                                -1.0, 1.0)))
        acc[-1] = acc[-2]
    return acc


def _simulate(rig: Rig, path: TimedPath, times: np.ndarray, steps: np.ndarray,
              chunk: int = 20000, kin: Kinematics | None = None,
              eye_motion: EyeMotion | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """Simulated joint positions (T, n) at the sample steps of a physics run of ``path``, the
    servos tracking IK on ``kin`` (default rig.kin), and the eye poses (T, 4, 4) (None
    without ``eye_motion``). Chunks of steps run on a thread (``mujoco.rollout`` releases the
    GIL) while this one solves the IK knots of the next."""
    knot_t = knot_times(path, times)
    ik = PathIK(rig, path.at(knot_t), knot_t, kin=kin)
    model, data = rig.model, mujoco.MjData(rig.model)
    data.qpos[rig.qpos_adr] = data.ctrl[rig.actuator_ids] = ik.through(0)[0]
    settle = 0 if eye_motion is None else eye_motion.start(model, data)
    mujoco.mj_forward(model, data)
    state = np.empty(mujoco.mj_stateSize(model, _STATE))
    mujoco.mj_getState(model, data, state, _STATE)
    qpos0 = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
    at = steps + settle                     # the samples' steps from the start of the rollout
    rows = np.empty((len(steps), len(state)))
    rows[at == 0] = state
    end = int(at[-1])
    spans = [(start, min(chunk, end - start)) for start in range(0, end, chunk)]
    controls = _Controls(rig, ik, knot_t, data.ctrl, settle, eye_motion)
    with ThreadPoolExecutor(1) as pool:
        ctrl = controls(*spans[0]) if spans else None
        for i, (start, n) in enumerate(spans):
            job = pool.submit(rollout.rollout, model, data, state, ctrl[None],
                              initial_warmstart=data.qacc_warmstart[None].copy())
            if i + 1 < len(spans):
                ctrl = controls(*spans[i + 1])
            states = job.result()[0][0]
            here = (at > start) & (at <= start + n)    # state i is after step start + i + 1
            rows[here] = states[at[here] - start - 1]
            state = states[-1]
    q = rows[:, qpos0 + rig.qpos_adr]
    q[at == 0] = ik.q[0]
    if not np.all(np.isfinite(rows[:, qpos0:])):
        raise SimError("physics mode: the simulation diverged (non-finite joint positions)")
    return q, None if eye_motion is None else eye_motion.eye.from_states(rows, qpos0)


class _Controls:
    """The servo setpoints (n, nu) of a chunk of steps: each joint's IK knots interpolated
    linearly, held at the first knot while settling (t < 0) and read ``servo_lead`` ahead once
    the path runs; the knots are solved as far as the chunk reaches; the head's motion."""

    def __init__(self, rig: Rig, ik: PathIK, knot_t: np.ndarray, ctrl0: np.ndarray,
                 settle: int, eye_motion: EyeMotion | None):
        self.rig, self.ik, self.knot_t, self.ctrl0 = rig, ik, knot_t, ctrl0.copy()
        self.settle, self.eye_motion = settle, eye_motion
        self.lead = float(np.max(rig.servo_lead, initial=0.0))

    def __call__(self, start: int, n: int) -> np.ndarray:
        dt = self.rig.model.opt.timestep
        t_ctrl = (start - self.settle + np.arange(n)) * dt
        reach = np.searchsorted(self.knot_t, t_ctrl[-1] + self.lead)
        knot_q = self.ik.through(reach)
        knot_t = self.knot_t[:len(knot_q)]
        ctrl = np.tile(self.ctrl0, (n, 1))
        for j, (aid, lead) in enumerate(zip(self.rig.actuator_ids, self.rig.servo_lead)):
            ctrl[:, aid] = np.interp(np.where(t_ctrl < 0, t_ctrl, t_ctrl + lead), knot_t,
                                     knot_q[:, j])
        if self.eye_motion is not None:
            ctrl[:, self.eye_motion.eye.head_actuators] = self.eye_motion.head_controls(t_ctrl)
        return ctrl


def _driven(rig, path, times, q_motor, rng, mode, err, eye=None) -> DrivenPath:
    if err is None:
        q_read, q_true, kin = rig.read_encoders(q_motor, rng), q_motor, None
    else:
        q_read, q_true, kin = err.read(q_motor, rng), err.links(rig, q_motor), err.kin
    positions, directions = rig.measured_tip(q_read, kin)
    true_pos, true_dir = rig.true_tip(mujoco.MjData(rig.model), q_true)
    truth = TipTrack(_frozen(true_pos), _frozen(true_dir), _frozen(q_true),
                     None if eye is None else _frozen(eye))
    return DrivenPath(_frozen(times), _frozen(positions), _frozen(directions), _frozen(q_read),
                       _frozen(path.at(times)), truth, mode)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a, dtype=float)
    a.flags.writeable = False
    return a
