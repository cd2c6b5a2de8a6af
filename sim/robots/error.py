"""Robot error: how the pose a rig reports differs from where its instrument really is.

``RobotError`` is the spec (frozen, hashable; every field off by default). ``RobotError.draw``
realises it once per rig: a nominal kinematic model (pinocchio) whose joint placements, tip
frame and joint zeros differ from the true MJCF by random calibration errors. MuJoCo's model is
never changed: it stays the true robot. Joint coordinates come in three kinds:

- motor: where the drives put the joints (the IK solution in kinematic mode, the simulated
  joints in physics mode). The encoders read the motor side.
- link: where the links really are: the motor position through a backlash dead band (a play
  operator) plus a static compliance deflection K^-1 J^T F under a constant tip load F. This
  transmission is quasi-static and applied after the servos, in both modes.
- read: encoder readings of the motor positions (noise, then quantisation).

The rig measures FK_nominal(read); the truth is MuJoCo's tip at the link positions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigurationError
from ..kinematics import Kinematics
from .base import Encoder, Rig, read_encoders


@dataclass(frozen=True)
class RobotError:
    """Robot error spec; per-joint tuples are in ``RobotSpec.joint_names`` order.

    link_std: [m] std of each component of the translation error of every joint placement
        and of the tip frame (link lengths / offsets, tool length).
    angle_std: [rad] std of each component of their rotation error (axis misalignment,
        squareness of stages, tool direction).
    offset_std: (n,) [m | rad] std of each joint's zero error, None = 0.
    encoders: (n,) encoders replacing the robot's own (``RobotSpec.encoders``), None = those.
    stiffness: (n,) [N/m | N m/rad] joint stiffness between encoder and link, None = rigid
        (inf allowed per joint).
    tip_force: (3,) [N] constant load on the tip, world frame (payload weight, cable drag,
        tool-tissue contact), deflecting the joints through ``stiffness``.
    backlash: (n,) [m | rad] dead band between motor (encoder) and link, None = 0.
    tip_noise: [m] encoder noise std sized at the tip, replacing every joint's own noise
        (``tip_noise_encoders``); None = the encoders' own.
    """

    link_std: float = 0.0
    angle_std: float = 0.0
    offset_std: tuple[float, ...] | None = None
    encoders: tuple[Encoder, ...] | None = None
    stiffness: tuple[float, ...] | None = None
    tip_force: tuple[float, float, float] = (0.0, 0.0, 0.0)
    backlash: tuple[float, ...] | None = None
    tip_noise: float | None = None

    def __post_init__(self):
        if self.tip_noise is not None:
            _check("tip_noise", np.array([self.tip_noise]), ">= 0 [m]", lambda v: v >= 0)
        for name in ("link_std", "angle_std"):
            _check(name, np.array([getattr(self, name)]), ">= 0", lambda v: v >= 0)
        for name in ("offset_std", "backlash", "stiffness", "tip_force"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(float(v) for v in np.ravel(value)))
        if self.encoders is not None:
            object.__setattr__(self, "encoders", tuple(self.encoders))
            if not all(isinstance(e, Encoder) for e in self.encoders):
                raise ConfigurationError(f"encoders: expected a tuple of Encoder, got "
                                         f"{self.encoders!r}")
            for e in self.encoders:
                _check("encoders", np.array([e.resolution, e.noise_std]), ">= 0",
                       lambda v: v >= 0)
        if len(self.tip_force) != 3:
            raise ConfigurationError(f"tip_force: expected 3 components [N], got "
                                     f"{len(self.tip_force)}")
        _check("tip_force", np.array(self.tip_force), "finite", np.isfinite)
        for name in ("offset_std", "backlash"):
            if getattr(self, name) is not None:
                _check(name, np.array(getattr(self, name)), ">= 0", lambda v: v >= 0)
        if self.stiffness is not None:
            _check("stiffness", np.array(self.stiffness), "> 0 (inf = rigid)",
                   lambda v: (v > 0) | np.isposinf(v), finite=False)

    @property
    def calibrated_exactly(self) -> bool:
        """True if the nominal model equals the true one (no calibration error to draw)."""
        return self.link_std == 0 and self.angle_std == 0 and not any(self.offset_std or ())

    def draw(self, rig: Rig, rng: np.random.Generator) -> DrawnRobotError:
        """Realise this error for ``rig``: always draws (n + 1, 3) translation, (n + 1, 3)
        rotation and (n,) offset standard normals from rng, in that order."""
        n = len(rig.spec.joint_names)
        for name in ("offset_std", "encoders", "stiffness", "backlash"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise ConfigurationError(f"{name}: expected {n} values, one per joint of "
                                         f"{rig.spec.name} {list(rig.spec.joint_names)}, got "
                                         f"{len(value)}")
        translations = rng.standard_normal((n + 1, 3)) * self.link_std
        rotations = rng.standard_normal((n + 1, 3)) * self.angle_std
        offsets = rng.standard_normal(n) * _per_joint(self.offset_std, n, 0.0)
        kin = (rig.kin if self.calibrated_exactly
               else rig.kin.perturbed(translations, rotations, offsets))
        encoders = self.encoders or rig.spec.encoders
        if self.tip_noise is not None:
            encoders = tip_noise_encoders(rig, encoders, self.tip_noise)
        return DrawnRobotError(
            self, kin, _frozen(translations), _frozen(rotations), _frozen(offsets), encoders,
            _frozen(_per_joint(self.stiffness, n, np.inf)),
            _frozen(_per_joint(self.backlash, n, 0.0)), _frozen(np.array(self.tip_force)))


@dataclass(frozen=True)
class DrawnRobotError:
    """One rig's realised error: ``kin`` the nominal kinematics the controller believes (base
    frame); the drawn translations, rotations (n + 1, 3) [m], [rad] and offsets (n,) [m | rad];
    encoders (n,); stiffness, backlash (n,); tip_force (3,) [N] world."""

    spec: RobotError
    kin: Kinematics = field(compare=False, repr=False)
    translations: np.ndarray = field(compare=False)
    rotations: np.ndarray = field(compare=False)
    offsets: np.ndarray = field(compare=False)
    encoders: tuple[Encoder, ...]
    stiffness: np.ndarray = field(compare=False)
    backlash: np.ndarray = field(compare=False)
    tip_force: np.ndarray = field(compare=False)

    def read(self, q_motor: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Encoder readings (..., n) of motor positions (..., n); draws like
        ``Rig.read_encoders``."""
        return read_encoders(q_motor, self.encoders, rng)

    def links(self, rig: Rig, q_motor: np.ndarray) -> np.ndarray:
        """True link positions (T, n) of a motor-position time series (T, n): backlash, then
        the compliance deflection."""
        q_motor = np.asarray(q_motor, dtype=float)
        return play(q_motor, self.backlash) + self.deflection(rig, q_motor)

    def deflection(self, rig: Rig, q: np.ndarray) -> np.ndarray:
        """Static joint deflections (T, n) [m | rad] K^-1 J(q)^T F under the tip load, with the
        true Jacobian at q (T, n); zero without load or compliance."""
        compliance = 1.0 / self.stiffness
        if not np.any(self.tip_force) or not np.any(compliance):
            return np.zeros_like(q)
        force_base = rig.T_world_base[:3, :3].T @ self.tip_force
        torques = np.array([rig.kin.jacobian(qi)[:3].T @ force_base for qi in q])
        return torques * compliance


def tip_noise_encoders(rig: Rig, encoders, noise: float) -> tuple[Encoder, ...]:
    """The encoders (n,) with their noise std set so that each joint alone moves the tip by
    ``noise`` [m] (std) at the home configuration: noise / |dp_tip/dq_j|, the translational
    Jacobian column's length (1 for a slide). A joint that does not move the tip point (a roll
    about the tool axis) keeps its own noise. Resolutions are kept."""
    J = rig.kin.jacobian(np.asarray(rig.spec.home, dtype=float))[:3]
    lever = np.linalg.norm(J, axis=0)
    return tuple(Encoder(e.resolution, noise / g if g > 1e-6 else e.noise_std)
                 for e, g in zip(encoders, lever))


def play(q_motor: np.ndarray, backlash: np.ndarray) -> np.ndarray:
    """Link positions (T, n) through a dead band of width backlash (n,) behind motor positions
    (T, n): the play operator, link_t = clip(link_{t-1}, q_t - b/2, q_t + b/2), link_0 = q_0.
    The link lags b/2 behind a moving motor and stands still for b after a reversal."""
    if not np.any(backlash):
        return q_motor
    half, link = 0.5 * np.asarray(backlash, dtype=float), np.empty_like(q_motor)
    lo, hi = (q_motor - half).T.tolist(), (q_motor + half).T.tolist()
    for j in range(q_motor.shape[1]):        # on Python floats: np.clip's min / max, exactly,
        x, out = float(q_motor[0, j]), [float(q_motor[0, j])]   # without its per-call cost
        for a, b in zip(lo[j][1:], hi[j][1:]):
            x = min(max(x, a), b)
            out.append(x)
        link[:, j] = out
    return link


def _per_joint(values, n: int, default: float) -> np.ndarray:
    return np.full(n, default) if values is None else np.array(values, dtype=float)


def _check(name: str, values: np.ndarray, expected: str, ok, finite: bool = True) -> None:
    good = ok(values) & (np.isfinite(values) if finite else ~np.isnan(values))
    if not np.all(good):
        raise ConfigurationError(f"robot error {name}: expected {expected}, got "
                                 f"{values.tolist()}")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a
