"""What every robot shares: its spec, encoders, the robot + instrument composition and the rig.

A ``Composition`` is one dm_control ``mjcf.RootElement``: the robot model with an instrument
attached at its ``tool_mount`` site (dm_control prefixes the instrument's names, so its tip site
is e.g. ``iioct_probe/tip``). A ``Rig`` compiles a composition for MuJoCo (base placed at
``T_world_base``) and builds pinocchio kinematics from the same MJCF with the base at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf

from ..errors import UnknownNameError
from ..frames import as_transform, quat_wxyz
from ..kinematics import Kinematics

ASSETS = Path(__file__).resolve().parents[2] / "assets"
INSTRUMENTS = {
    "iioct_probe": ASSETS / "instruments" / "iioct_probe" / "iioct_probe.xml",
    "needle": ASSETS / "instruments" / "needle" / "needle.xml",
}
MOUNT_SITE = "tool_mount"
TIP_SITE = "tip"
BASE_BODY = "base"


@dataclass(frozen=True)
class Encoder:
    """A joint encoder: Gaussian noise ``noise_std`` then quantisation to ``resolution``
    (both [m] or [rad]; resolution 0 reads the noisy value unquantised)."""

    resolution: float
    noise_std: float = 0.0


@dataclass(frozen=True)
class RobotSpec:
    """One robot model: MJCF paths, joint/actuator names (joint order of every q), the home
    configuration (n,), the joints IK moves by default, one encoder per joint."""

    name: str
    asset: Path
    scene: Path
    joint_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    home: tuple[float, ...]
    ik_joints: tuple[str, ...]
    encoders: tuple[Encoder, ...]
    default_instrument: str


@dataclass(frozen=True)
class Composition:
    """A robot with an instrument attached; ``tip_site`` is the resolved (prefixed) name."""

    spec: RobotSpec
    instrument: str
    mjcf_model: mjcf.RootElement = field(compare=False)
    tip_site: str


def instrument_path(name: str) -> Path:
    """Path of an instrument MJCF by name; raises UnknownNameError naming the choices."""
    if name not in INSTRUMENTS:
        raise UnknownNameError(f"unknown instrument {name!r}; expected one of "
                               f"{sorted(INSTRUMENTS)}")
    return INSTRUMENTS[name]


def compose(spec: RobotSpec, instrument: str | None = None,
            T_world_base: np.ndarray | None = None) -> Composition:
    """A fresh robot + instrument MJCF; the base body placed at T_world_base (4, 4) if given."""
    instrument = spec.default_instrument if instrument is None else instrument
    tool = mjcf.from_path(str(instrument_path(instrument)))
    root = mjcf.from_path(str(spec.asset))
    root.find("site", MOUNT_SITE).attach(tool)
    if T_world_base is not None:
        T = as_transform(T_world_base, "T_world_base")
        base = root.find("body", BASE_BODY)
        base.pos, base.quat = T[:3, 3], quat_wxyz(T[:3, :3])
    return Composition(spec, instrument, root, f"{tool.model}/{TIP_SITE}")


def read_encoders(q: np.ndarray, encoders, rng: np.random.Generator) -> np.ndarray:
    """Encoder readings of joint positions q (..., n): noise, then quantisation per joint."""
    q = np.asarray(q, dtype=float)
    res, std, step, quantises = _encoder_arrays(tuple(encoders))
    noisy = q + rng.standard_normal(q.shape) * std
    quantised = np.round(noisy / step) * res
    return np.where(quantises, quantised, noisy)


@lru_cache(maxsize=64)
def _encoder_arrays(encoders: tuple) -> tuple[np.ndarray, ...]:
    """(resolution, noise std, quantisation step (1 where none), quantises) (n,) each of the
    encoders, made once per set (the servo loops read them every control period)."""
    res = np.array([e.resolution for e in encoders])
    std = np.array([e.noise_std for e in encoders])
    out = (res, std, np.where(res > 0, res, 1.0), res > 0)
    for a in out:
        a.setflags(write=False)
    return out


class Rig:
    """One robot + instrument, simulated: the MuJoCo model (world frame, base at T_world_base)
    and pinocchio kinematics (base frame) of the same MJCF, with name-resolved indices.

    ``model`` may be a larger compiled scene holding this robot with names prefixed by
    ``prefix``; then T_world_base must be where that scene puts the robot base.
    """

    def __init__(self, spec: RobotSpec, instrument: str | None = None,
                 T_world_base: np.ndarray | None = None, model: mujoco.MjModel | None = None,
                 prefix: str = ""):
        self.spec = spec
        self.T_world_base = (np.eye(4) if T_world_base is None
                             else as_transform(T_world_base, "T_world_base"))
        canonical = compose(spec, instrument)
        self.instrument, self.tip_site = canonical.instrument, prefix + canonical.tip_site
        self.kin = Kinematics.from_mjcf(canonical.mjcf_model, spec.joint_names,
                                        canonical.tip_site)
        if model is None:
            placed = compose(spec, instrument, self.T_world_base).mjcf_model
            model = mujoco.MjModel.from_xml_string(placed.to_xml_string(), placed.get_assets())
        self.model = model
        self.qpos_adr = np.array([model.joint(prefix + n).qposadr[0] for n in spec.joint_names])
        self.dof_adr = np.array([model.joint(prefix + n).dofadr[0] for n in spec.joint_names])
        self.actuator_ids = np.array([model.actuator(prefix + n).id
                                      for n in spec.actuator_names])
        self.site_id = model.site(self.tip_site).id

    @property
    def servo_lead(self) -> np.ndarray:
        """(n,) kv / kp of each position actuator [s]: the lag of the servo on a ramp."""
        bias = self.model.actuator_biasprm[self.actuator_ids]
        return bias[:, 2] / bias[:, 1]

    def measured_tip(self, q_read: np.ndarray,
                     kin: Kinematics | None = None) -> tuple[np.ndarray, np.ndarray]:
        """World tip positions and directions (T, 3) each from encoder readings (T, n), by FK
        of ``kin`` (default: this rig's own model; a nominal one from ``RobotError.draw``)."""
        R, t = self.T_world_base[:3, :3], self.T_world_base[:3, 3]
        kin = self.kin if kin is None else kin
        out = np.array([np.concatenate(kin.tip(q)) for q in q_read]).reshape(-1, 6)
        return out[:, :3] @ R.T + t, out[:, 3:] @ R.T

    def measured_position(self, q_read: np.ndarray, kin: Kinematics | None = None) -> np.ndarray:
        """World tip position (3,) from one encoder reading (n,): ``measured_tip`` of one,
        without its batch arrays (the servo loop reads it every control period)."""
        kin = self.kin if kin is None else kin
        return kin.tip(q_read)[0] @ self.T_world_base[:3, :3].T + self.T_world_base[:3, 3]

    def true_tip(self, data: mujoco.MjData, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact world tip positions and directions (T, 3) of MuJoCo's site at q (T, n)."""
        pos, dirs = np.empty((len(q), 3)), np.empty((len(q), 3))
        for i, qi in enumerate(q):
            data.qpos[self.qpos_adr] = qi
            mujoco.mj_kinematics(self.model, data)
            pos[i] = data.site_xpos[self.site_id]
            dirs[i] = data.site_xmat[self.site_id].reshape(3, 3)[:, 2]
        return pos, dirs

    def read_encoders(self, q: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Encoder readings (..., n) of true joint positions q (..., n)."""
        return read_encoders(q, self.spec.encoders, rng)

