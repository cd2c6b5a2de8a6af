"""Pinocchio kinematics of a robot + instrument, built from the same MJCF that MuJoCo simulates.

The composed dm_control model is exported (XML + assets) to a temporary directory and parsed by
``pin.buildModelFromMJCF``. Joints are mapped by name, never by index (the parser's joint order
and quaternion convention, xyzw against MuJoCo's wxyz, are its own). The parser turns sites into
frames but places a site that sits in a joint-less (welded) body, such as an instrument attached
at a mount site, relative to the joint frame, dropping the welded bodies' offsets (pin 4.1).
The tip frame is therefore added here: the parser's BODY frame of the site's body (placed
correctly) composed with the site's pose in that body as MuJoCo compiles it. A parity test
checks the tip pose against MuJoCo's ``data.site(...)`` at random configurations.

Frames: ``base`` is the MJCF world of the robot model (the robot base; for the RCM robot its
origin is the RCM point); ``T_base_tip`` maps tip-frame points into the base frame.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
from dm_control import mjcf

from .errors import (
    ConfigurationError,
    SimError,
    UnknownNameError,
    UnreachableTargetError,
)
from .frames import as_vector


@dataclass(frozen=True)
class IKResult:
    """q: (n,) joint positions [m | rad] in ``Kinematics.joint_names`` order; position_error [m]
    and direction_error (|z - z_target|, 0 without a direction target) at q; iterations."""

    q: np.ndarray
    position_error: float
    direction_error: float
    iterations: int


def build_pinocchio_model(mjcf_model: mjcf.RootElement) -> pin.Model:
    """Parse a dm_control MJCF model with pinocchio (exported with its assets to a temp dir)."""
    with tempfile.TemporaryDirectory(prefix="eyesim_pin_") as tmp:
        mjcf.export_with_assets(mjcf_model, tmp, "model.xml")
        return pin.buildModelFromMJCF(str(Path(tmp) / "model.xml"))


class Kinematics:
    """Tip forward kinematics, Jacobian and IK of one pinocchio model, in the base frame.

    Every ``q`` is (n,) in ``joint_names`` order [m for slides, rad for hinges]. ``offsets``
    (n,) [m | rad], if given, are added to every q before the model sees it: joint-zero errors
    of a nominal model (``perturbed``); the limits are shifted to match.
    """

    def __init__(self, model: pin.Model, joint_names, tip_frame: str, offsets=None):
        self.model, self.data = model, model.createData()
        self.joint_names = tuple(joint_names)
        self.tip_frame = tip_frame
        self._qi, self._vi = _joint_indices(model, self.joint_names)
        self._frame = _frame_id(model, tip_frame)
        self.offsets = None if offsets is None else _offsets(offsets, len(self.joint_names))
        shift = 0.0 if self.offsets is None else self.offsets
        self.lower = model.lowerPositionLimit[self._qi] - shift
        self.upper = model.upperPositionLimit[self._qi] - shift
        self._q = pin.neutral(model)

    @classmethod
    def from_mjcf(cls, mjcf_model: mjcf.RootElement, joint_names, tip_site: str):
        """Kinematics of a dm_control model (e.g. ``Composition.mjcf_model``) at its site
        ``tip_site``."""
        model = build_pinocchio_model(mjcf_model)
        mj_model = mujoco.MjModel.from_xml_string(mjcf_model.to_xml_string(),
                                                  mjcf_model.get_assets())
        return cls(model, joint_names, add_site_frame(model, mj_model, tip_site))

    def perturbed(self, translations, rotations, offsets) -> "Kinematics":
        """A copy whose kinematic parameters differ (this model is untouched): translations [m]
        and rotation vectors [rad], (n + 1, 3) each, compose each joint placement (rows in
        ``joint_names`` order) and, last row, the tip frame's as placement * (exp(rotation),
        translation), i.e. in the joint's (tip's) own frame; offsets (n,) [m | rad] or None."""
        n = len(self.joint_names)
        dt, dr = (np.asarray(a, dtype=float) for a in (translations, rotations))
        if dt.shape != (n + 1, 3) or dr.shape != (n + 1, 3):
            raise ConfigurationError(f"placement errors: expected ({n + 1}, 3) each, got "
                                     f"{dt.shape} and {dr.shape}")
        model = pin.Model(self.model)
        for k, name in enumerate(self.joint_names):
            jid = model.getJointId(name)
            model.jointPlacements[jid] = _nudged(model.jointPlacements[jid], dt[k], dr[k])
        frame = model.frames[self._frame]
        frame.placement = _nudged(frame.placement, dt[n], dr[n])
        return Kinematics(model, self.joint_names, self.tip_frame, offsets)

    def forward(self, q) -> np.ndarray:
        """(4, 4) T_base_tip at q."""
        self._update(q)
        return self.data.oMf[self._frame].homogeneous.copy()

    def tip(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Tip position (3,) [m] and beam direction (3,) (unit +z of the tip frame), base frame."""
        self._update(q)
        placement = self.data.oMf[self._frame]
        return placement.translation.copy(), placement.rotation[:, 2].copy()

    def jacobian(self, q) -> np.ndarray:
        """(6, n) Jacobian of the tip: rows (linear velocity of the tip point [m/s], angular
        velocity [rad/s]) in the base frame per unit joint velocity."""
        J = pin.computeFrameJacobian(self.model, self.data, self._config(q), self._frame,
                                     pin.LOCAL_WORLD_ALIGNED)
        return J[:, self._vi]

    def clip(self, q) -> np.ndarray:
        """q clipped to the joint limits."""
        return np.minimum(np.maximum(np.asarray(q, dtype=float), self.lower), self.upper)

    def solve_ik(self, position, q0, direction=None, joints=None, tol: float = 1e-10,
                 direction_tol: float = 1e-9, max_iterations: int = 100,
                 damping: float = 1e-6) -> IKResult:
        """Damped least squares to a tip ``position`` (3,) [m], optionally a beam ``direction``
        (3,), moving only ``joints`` (names; default all), within the joint limits, from q0.

        Raises UnreachableTargetError saying how far off the closest configuration found is.
        """
        target = as_vector(position, "position")
        z_target = None if direction is None else as_vector(direction, "direction", unit=True)
        cols = self._columns(joints)
        q = self.clip(q0)
        for it in range(max_iterations + 1):
            r, J = self._residual(q, target, z_target)
            pos_err = _norm(r[:3])
            dir_err = _norm(r[3:]) if z_target is not None else 0.0
            if pos_err <= tol and dir_err <= direction_tol:
                return IKResult(q, pos_err, dir_err, it)
            Jc = J[:, cols]
            A = Jc @ Jc.T
            A.flat[::len(r) + 1] += damping ** 2
            step = Jc.T @ np.linalg.solve(A, -r)
            q_new = q.copy()
            q_new[cols] += step
            q_new = self.clip(q_new)
            if it == max_iterations or np.max(np.abs(q_new - q)) < 1e-15:
                break
            q = q_new
        raise UnreachableTargetError(self._unreachable(target, q, pos_err, dir_err, it))

    def _residual(self, q, target, z_target):
        """Residual (3,) or (6,) and its Jacobian rows (3|6, n) w.r.t. all joints."""
        J = self.jacobian(q)
        pin.updateFramePlacement(self.model, self.data, self._frame)
        placement = self.data.oMf[self._frame]
        r_pos = placement.translation - target
        if z_target is None:
            return r_pos, J[:3]
        z = placement.rotation[:, 2]
        J_dir = -pin.skew(z) @ J[3:]                # dz/dt = omega x z
        return np.concatenate([r_pos, z - z_target]), np.vstack([J[:3], J_dir])

    def _unreachable(self, target, q, pos_err, dir_err, iterations) -> str:
        at_limit = [n for n, v, lo, hi in zip(self.joint_names, q, self.lower, self.upper)
                    if np.isclose(v, lo, atol=1e-12) or np.isclose(v, hi, atol=1e-12)]
        return (f"tip target {np.round(target * 1e3, 4).tolist()} mm unreachable: the closest "
                f"configuration found is {pos_err * 1e6:.3f} µm off (direction error "
                f"{dir_err:.2e}) after {iterations} iterations; joints at a limit: {at_limit}")

    def _columns(self, joints) -> np.ndarray:
        if joints is None:
            return np.arange(len(self.joint_names))
        unknown = [j for j in joints if j not in self.joint_names]
        if unknown:
            raise UnknownNameError(f"IK joints: expected names from {list(self.joint_names)}, "
                                   f"got {unknown}")
        return np.array([self.joint_names.index(j) for j in joints])

    def _config(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (len(self.joint_names),):
            raise ConfigurationError(f"q: expected shape ({len(self.joint_names)},), got "
                                     f"{q.shape}")
        self._q[self._qi] = q if self.offsets is None else q + self.offsets
        return self._q

    def _update(self, q) -> None:
        pin.forwardKinematics(self.model, self.data, self._config(q))
        pin.updateFramePlacement(self.model, self.data, self._frame)


def add_site_frame(model: pin.Model, mj_model: mujoco.MjModel, site: str) -> str:
    """Add a frame at MuJoCo site ``site`` to ``model`` (in place); returns its frame name."""
    sid = mj_model.site(site).id
    body = mj_model.body(mj_model.site_bodyid[sid]).name
    if not model.existFrame(body, pin.BODY):
        raise SimError(f"site {site!r}: its body {body!r} is not a pinocchio BODY frame")
    parent = model.getFrameId(body, pin.BODY)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, mj_model.site_quat[sid])          # wxyz -> row-major matrix
    local = pin.SE3(R.reshape(3, 3), mj_model.site_pos[sid].copy())
    name = f"{site}@{body}"
    frame = model.frames[parent]
    model.addFrame(pin.Frame(name, frame.parentJoint, parent, frame.placement * local,
                             pin.OP_FRAME))
    return name


def _nudged(placement: pin.SE3, translation: np.ndarray, rotation: np.ndarray) -> pin.SE3:
    """placement * (exp(rotation), translation): a small error in the placement's own frame."""
    return placement * pin.SE3(pin.exp3(rotation), translation)


def _offsets(offsets, n: int) -> np.ndarray:
    o = np.asarray(offsets, dtype=float)
    if o.shape != (n,) or not np.all(np.isfinite(o)):
        raise ConfigurationError(f"joint offsets: expected a finite ({n},) array [m | rad], got "
                                 f"shape {o.shape}")
    return o


def _joint_indices(model: pin.Model, names) -> tuple[np.ndarray, np.ndarray]:
    """Configuration and velocity indices of 1-DoF joints by name; the model has no others."""
    qi, vi = [], []
    for name in names:
        if not model.existJointName(name):
            raise SimError(f"joint {name!r} not in the pinocchio model; it has "
                           f"{list(model.names)[1:]}")
        jid = model.getJointId(name)
        if model.nqs[jid] != 1:
            raise SimError(f"joint {name!r}: expected 1 DoF, got nq={model.nqs[jid]}")
        qi.append(model.idx_qs[jid])
        vi.append(model.idx_vs[jid])
    if model.nq != len(names):
        raise SimError(f"pinocchio model: expected nq={len(names)} ({list(names)}), "
                       f"got {model.nq} ({list(model.names)[1:]})")
    return np.array(qi), np.array(vi)


def _frame_id(model: pin.Model, name: str) -> int:
    if not model.existFrame(name):
        raise SimError(f"frame {name!r} not in the pinocchio model; frames: "
                       f"{[f.name for f in model.frames]}")
    return model.getFrameId(name)


def _norm(v: np.ndarray) -> float:
    """Euclidean norm of a 1-D vector, as np.linalg.norm computes it (without its overhead)."""
    return math.sqrt(float(v @ v))
