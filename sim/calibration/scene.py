"""The OCT-to-robot calibration scene of seed 001: SHER carrying the 80 um needle, a
microscope-integrated OCT looking down, and a target under it (the aluminium board or an
open-sky retina patch). Numbers: assets/fixtures/target_board/README.md.

    scene = build_calibration_scene("board")                    # this module
    cscan, servo = image_at(scene, scene.volume_center, rng)    # sim.calibration.render
    tip = tip_truth(scene, cscan)                # sim.calibration.truth, evaluation only

This module builds and moves the scene and renders nothing: ``sim.calibration.render``
imports from here (the geom groups, ``move_to``), never the reverse.

Layout (world frame, +z up): the target's top surface is centred at ``TARGET_CENTER``; the
scanner pivot sits ``scan_length`` above it, beams down, U = +x, W = +y, V = -z; the window top
is ``target_depth`` above the target surface, so the target shows at that displayed depth. SHER
holds roll = pi/2 and tilt = TOOL_TILT still (seed 001, III-A) so that the needle lies in the
x-z plane pointing toward +x (+U) and down; its tilt range (30 deg) cannot reach a 45 deg
insertion, so the base is pitched about y by the rest (``needle_elevation``). The robot's XYZ
axes are therefore not the OCT's: T_base_oct carries that pitch, for the calibration to find.
The base is placed so that the needle tip is at the volume centre with the stages at mid travel
(+-25 mm, far beyond the 3 mm volume).

OCT visibility: the renderer casts against geom groups ``VISIBLE_GROUPS`` = retina (1),
instruments (3) and fixtures (5). The board (group 5) and the needle (group 3) are drawn as
metal (a bright top, a shadow below), the retina's ILM (group 1) as layered tissue.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
from dm_control import mjcf

from ..errors import OctError, UnknownNameError
from ..eye_model import GROUP_RETINA, add_mesh
from ..frames import apply, quat_wxyz
from ..oct.spec import ScannerSpec, check_fields
from ..robots import sher
from ..robots.base import Rig, compose
from ..scene import scene_root
from ..servo import ServoResult, servo_to
from .board import TargetBoardSpec, board_mesh, hole_centres
from .retina import RPE_DEPTH, RetinaPatchSpec, patch_mesh

TARGETS = ("board", "retina")
GROUP_INSTRUMENTS, GROUP_FIXTURES = 3, 5
VISIBLE_GROUPS = (GROUP_RETINA, GROUP_INSTRUMENTS, GROUP_FIXTURES)
TARGET_CENTER = np.array([0.0, 0.0, 0.10])   # [m] world centre of the target's top surface
DEPTH_PIXEL = 3.6e-6             # [m] in air, seed 001 II-B: 1024 px -> 3.69 mm optical
FIELD = 3e-3                     # [m] fast and slow scan extent, seed 001 II-B
N_ASCANS, N_DEPTH = 512, 1024    # U x V x W = 512 x 1024 x 512, seed 001 Fig. 2
# [m] fan pivot above the target (~ the focal length of a microscope objective). The fan
# shows a flat board sagging by X^2 / (2 L) = 7.5 um (2 px) at the field edge.
SCAN_LENGTH = 150e-3
TARGET_DEPTH = 2.4e-3            # [m] displayed depth of the target surface below the top
TOOL_ROLL, TOOL_TILT = 0.5 * np.pi, -0.5      # [rad] SHER's rotary joints, held still
NEEDLE_ELEVATION = np.deg2rad(45.0)           # [rad] needle axis above the target plane
_PREFIX = "sher/"
# ScannerSpec fields derived from the CalibSceneSpec (they place the scanner over the target)
PLACED = ("scan_law", "scan_length", "zero_delay", "surface_depth", "T_world_scanner")


@dataclass(frozen=True)
class CalibSceneSpec:
    """Geometry of a calibration scene; angles [rad], lengths [m]. scan_law: ScannerSpec's
    ("fan" from a pivot ``scan_length`` above the target, or "telecentric")."""

    board: TargetBoardSpec = field(default_factory=TargetBoardSpec)
    retina: RetinaPatchSpec = field(default_factory=RetinaPatchSpec)
    needle_elevation: float = NEEDLE_ELEVATION
    tool_tilt: float = TOOL_TILT
    target_yaw: float = 0.0
    scan_law: str = "fan"
    scan_length: float = SCAN_LENGTH
    target_depth: float = TARGET_DEPTH


@dataclass(frozen=True, eq=False)
class CalibScene:
    """A compiled calibration scene. ``data`` holds the current state (``set_q``); everything
    else is fixed. T_world_target: (4, 4) target frame (board top / ILM centre, +z up);
    q_home: (5,) SHER joints with the tip at the volume centre; needle_geoms: ids of the
    instrument geoms; ilm_geom, rpe_geom: retina surfaces (None for the board); holes_target:
    (K, 3) hole centres in the target frame [m] (empty for the retina)."""

    target: str
    spec: CalibSceneSpec
    model: mujoco.MjModel = field(repr=False)
    data: mujoco.MjData = field(repr=False)
    rig: Rig = field(repr=False)
    scanner: ScannerSpec
    T_world_target: np.ndarray
    q_home: np.ndarray
    needle_geoms: np.ndarray
    ilm_geom: int | None
    rpe_geom: int | None
    holes_target: np.ndarray

    @property
    def T_world_oct(self) -> np.ndarray:
        """(4, 4) oct image frame (volume corner; U, V, W axes) in the world."""
        s = self.scanner
        return s.T_world_scanner @ s.T_scanner_oct(s.zero_delay)

    @property
    def T_world_base(self) -> np.ndarray:
        """(4, 4) SHER base frame (the robot frame of the encoders) in the world."""
        return self.rig.T_world_base

    @property
    def T_base_oct(self) -> np.ndarray:
        """(4, 4) the map the calibration estimates: oct frame -> robot base frame."""
        return np.linalg.inv(self.T_world_base) @ self.T_world_oct

    @property
    def volume_center(self) -> np.ndarray:
        """(3,) world position of the centre of the imaged volume [m]."""
        extent = np.array([self.scanner.field[0], self.scanner.depth_range,
                           self.scanner.field[1]])
        return apply(self.T_world_oct, 0.5 * extent)

    @property
    def holes_world(self) -> np.ndarray:
        """(K, 3) board hole centres on its top surface, world frame [m]."""
        return apply(self.T_world_target, self.holes_target)

    @property
    def n_tissue(self) -> float | None:
        """Index below the ILM (retina), None for the board."""
        return self.spec.retina.n_tissue if self.target == "retina" else None

    @property
    def needle_radius(self) -> float:
        return float(self.model.geom(_PREFIX + "needle/shaft").size[0])

    @property
    def q(self) -> np.ndarray:
        """(5,) current true joint positions."""
        return self.data.qpos[self.rig.qpos_adr].copy()

    @property
    def tip_world(self) -> np.ndarray:
        """(3,) current exact needle tip (MuJoCo site) [m]."""
        return self.data.site_xpos[self.rig.site_id].copy()

    def set_q(self, q) -> None:
        """Put the robot at joints q (5,) at rest, servos holding it, kinematics updated."""
        self.data.qpos[self.rig.qpos_adr] = q
        self.data.qvel[self.rig.dof_adr] = 0.0
        self.data.ctrl[self.rig.actuator_ids] = q
        mujoco.mj_forward(self.model, self.data)


def build_calibration_scene(target: str = "board", spec: CalibSceneSpec | None = None,
                            **scanner_overrides) -> CalibScene:
    """Compose and compile SHER + needle, the OCT and ``target`` ("board" | "retina");
    ``scanner_overrides`` replace ScannerSpec fields (e.g. snr_db; not the ``PLACED`` ones,
    see ``calibration_scanner``)."""
    if target not in TARGETS:
        raise UnknownNameError(f"unknown calibration target {target!r}; expected one of "
                               f"{list(TARGETS)}")
    spec = CalibSceneSpec() if spec is None else spec
    T_world_target = _target_pose(spec)
    scanner = calibration_scanner(spec, **scanner_overrides)
    q_home = np.array([0.0, 0.0, 0.0, TOOL_ROLL, spec.tool_tilt])
    centre = apply(scanner.T_world_scanner @ scanner.T_scanner_oct(scanner.zero_delay),
                   0.5 * np.array([scanner.field[0], scanner.depth_range, scanner.field[1]]))
    T_world_base = _base_pose(spec, q_home, centre)
    root = scene_root("eyesim_calibration")
    frame = root.worldbody.attach(_target_mjcf(target, spec))
    frame.pos, frame.quat = T_world_target[:3, 3], quat_wxyz(T_world_target[:3, :3])
    root.worldbody.attach(compose(sher.SPEC, "needle", T_world_base).mjcf_model)
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    rig = Rig(sher.SPEC, "needle", T_world_base, model=model, prefix=_PREFIX)
    scene = CalibScene(target, spec, model, mujoco.MjData(model), rig, scanner, T_world_target,
                       q_home, _geoms_named(model, _PREFIX + "needle/"),
                       *_retina_geoms(model, target),
                       hole_centres(spec.board) if target == "board" else np.zeros((0, 3)))
    scene.set_q(q_home)
    return scene


def calibration_scanner(spec: CalibSceneSpec, **overrides) -> ScannerSpec:
    """Seed 001's OCT over the target of ``spec``: 512 x 1024 x 512 over 3 x 3.69 x 3 mm (in
    air, n_display = 1), window top fixed (zero_delay) so every volume shares one oct frame.
    ``overrides`` replace ScannerSpec fields; the ``PLACED`` ones come from ``spec`` only
    (OctError)."""
    placed = sorted(set(PLACED) & set(overrides))
    if placed:
        raise OctError(f"calibration_scanner: expected {placed} in the CalibSceneSpec "
                       f"(they place the scanner over the target), got them as scanner "
                       f"overrides")
    check_fields(overrides, "calibration_scanner", placed=PLACED)
    T = np.eye(4)
    T[:3, 3] = TARGET_CENTER + [0.0, 0.0, spec.scan_length]
    settings = dict(n_fast=N_ASCANS, n_slow=N_ASCANS, n_depth=N_DEPTH,
                    depth_range=N_DEPTH * DEPTH_PIXEL, n_display=1.0, field=(FIELD, FIELD),
                    scan_length=spec.scan_length, scan_law=spec.scan_law,
                    zero_delay=spec.scan_length - spec.target_depth,
                    surface_depth=spec.target_depth)
    settings.update(overrides)
    return ScannerSpec(T_world_scanner=T, **settings)


def move_to(scene: CalibScene, tip_world, rng: np.random.Generator,
            **servo_options) -> ServoResult:
    """Servo the needle tip to ``tip_world`` (3,) [m] with seed 001's controller
    (``sim.servo.servo_to``: stages only, from the current state) and leave the scene in the
    settled state (``set_q``). ``servo_options``: ``servo_to``'s gain, tolerance, ..."""
    result = servo_to(scene.rig, tip_world, rng, q0=scene.q, **servo_options)
    scene.set_q(result.q)
    return result


def encoder_tip(scene: CalibScene, servo: ServoResult) -> np.ndarray:
    """(3,) needle tip in the robot base frame [m] from the encoder readings after settling
    (what the robot reports; seed 001's "recorded robot positions")."""
    return scene.rig.kin.tip(servo.q_read)[0]


def _target_pose(spec: CalibSceneSpec) -> np.ndarray:
    c, s = np.cos(spec.target_yaw), np.sin(spec.target_yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = TARGET_CENTER
    return T


def _base_pose(spec: CalibSceneSpec, q_home: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """T_world_base: pitched about y so the needle is ``needle_elevation`` above the target
    plane, and placed so the home tip is at ``centre`` (3,) [m]."""
    tip, axis = Rig(sher.SPEC, "needle").kin.tip(q_home)
    beta = np.arctan2(axis[0], -axis[2]) - (0.5 * np.pi - spec.needle_elevation)
    c, s = np.cos(beta), np.sin(beta)
    T = np.eye(4)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    T[:3, 3] = centre - T[:3, :3] @ tip
    return T


def _target_mjcf(target: str, spec: CalibSceneSpec) -> mjcf.RootElement:
    """The board (group 5, aluminium grey) or the retina patch (ILM and RPE, group 1)."""
    if target == "board":
        root = mjcf.RootElement(model="target_board")
        body = root.worldbody.add("body", name="board")
        add_mesh(root, body, "board", board_mesh(spec.board), GROUP_FIXTURES,
                  [0.75, 0.76, 0.78, 1])
        return root
    root = mjcf.RootElement(model="retina_patch")
    body = root.worldbody.add("body", name="patch")
    add_mesh(root, body, "ilm", patch_mesh(spec.retina), GROUP_RETINA, [0.85, 0.45, 0.4, 1])
    add_mesh(root, body, "rpe", patch_mesh(spec.retina, RPE_DEPTH), GROUP_RETINA,
              [0.35, 0.2, 0.15, 1])
    return root


def _geoms_named(model: mujoco.MjModel, prefix: str) -> np.ndarray:
    return np.array([i for i in range(model.ngeom) if model.geom(i).name.startswith(prefix)])


def _retina_geoms(model: mujoco.MjModel, target: str) -> tuple[int | None, int | None]:
    if target != "retina":
        return None, None
    return model.geom("retina_patch/ilm").id, model.geom("retina_patch/rpe").id
