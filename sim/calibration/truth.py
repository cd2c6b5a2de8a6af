"""Ground truth of a calibration volume, for evaluation only (the calibration pipeline sees the
volume, its voxel size, the encoder tip positions and annotations, nothing here).

Points in the oct frame are in metres, (u du, v dv, w dw) continuous. Three positions of one
world point are told apart: ``oct`` = T_oct_world p (where a distortion-free, refraction-free
OCT would draw it), ``displayed`` = where this OCT draws it (fan, and for a point below the
ILM the optical path n d and the Snell bend), and the world point itself.

The needle tip site is the centre of the needle's flat end face; the OCT sees only the
needle's upper surface, so the outermost needle point it can show is the rim point of that face
nearest the scanner, ``top`` = tip + r * unit(component of -beam perpendicular to the needle
axis), r = 40 um: at 45 deg it lies 28 um ahead and 28 um above the tip site, a constant offset
in the robot frame while the tool does not rotate (seed 001 moves the stages only).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import OctError
from ..frames import apply as _apply
from .render import CalibCScan
from .scene import CalibScene


@dataclass(frozen=True)
class TipTruth:
    """Exact needle tip of one volume [m]. world, base: tip site in the world and robot base
    frames (3,); oct: T_oct_world @ world (the oct frame of the volume's scanner); displayed:
    where the OCT draws it (oct frame, NaN outside the field); top_world, top_displayed: the
    outermost visible needle point (module docstring); axis: (3,) unit needle direction
    (toward the tip); depth_below_ilm: vertical depth of the tip site under the ILM [m] (< 0
    above it; NaN for the board)."""

    world: np.ndarray
    base: np.ndarray
    oct: np.ndarray
    displayed: np.ndarray
    top_world: np.ndarray
    top_displayed: np.ndarray
    axis: np.ndarray
    depth_below_ilm: float


@dataclass(frozen=True)
class BoardTruth:
    """Board hole centres on the top surface [m]: world (K, 3), oct (K, 3) (T_oct_world),
    displayed (K, 3) (oct frame; NaN outside the field)."""

    world: np.ndarray
    oct: np.ndarray
    displayed: np.ndarray


def tip_truth(scene: CalibScene, cscan: CalibCScan) -> TipTruth:
    """The tip of ``scene`` in its current state, which must be the state ``cscan`` was
    rendered in (as ``image_at`` leaves it)."""
    tip = scene.tip_world
    axis = scene.data.site_xmat[scene.rig.site_id].reshape(3, 3)[:, 2].copy()
    beam = _beam_direction(scene, cscan, tip)
    up = -beam - (-beam @ axis) * axis
    top = tip + scene.needle_radius * up / np.linalg.norm(up)
    shown = displayed(scene, cscan, np.vstack([tip, top]))
    depth = float(ilm_depth(scene, tip[None])[0]) if scene.target == "retina" else np.nan
    return TipTruth(tip, _apply(np.linalg.inv(scene.T_world_base), tip),
                    _apply(np.linalg.inv(cscan.truth.T_world_oct), tip), shown[0], top, shown[1],
                    axis, depth)


def board_truth(scene: CalibScene, cscan: CalibCScan) -> BoardTruth:
    """The board's hole centres in the world, the oct frame and as ``cscan`` displays them."""
    if scene.target != "board":
        raise OctError(f"board_truth: expected a board scene, got target {scene.target!r}")
    world = scene.holes_world
    return BoardTruth(world, _apply(np.linalg.inv(cscan.truth.T_world_oct), world),
                      displayed(scene, cscan, world))


def displayed(scene: CalibScene, cscan: CalibCScan, points_world: np.ndarray) -> np.ndarray:
    """(N, 3) oct-frame positions [m] where ``cscan`` displays world points (N, 3): through
    the air beams, or for points under the ILM through the refracted beams."""
    p = np.atleast_2d(np.asarray(points_world, dtype=float))
    out = np.full(p.shape, np.nan)
    under = ilm_depth(scene, p) > 0 if cscan.tissue is not None else np.zeros(len(p), bool)
    if (~under).any():
        out[~under] = cscan.truth.world_to_image(p[~under])
    if under.any():
        out[under] = cscan.tissue.world_to_image(p[under])
    return out


def ilm_depth(scene: CalibScene, points_world: np.ndarray) -> np.ndarray:
    """(N,) vertical depth [m] of world points below the retina's ILM (< 0 above it)."""
    if scene.target != "retina":
        raise OctError(f"ilm_depth: expected a retina scene, got target {scene.target!r}")
    local = _apply(np.linalg.inv(scene.T_world_target), np.atleast_2d(points_world))
    return scene.spec.retina.height(local[:, :2]) - local[:, 2]


def _beam_direction(scene: CalibScene, cscan: CalibCScan, point: np.ndarray) -> np.ndarray:
    """(3,) unit direction of the beam nearest ``point``, in the medium the point is in."""
    truth = cscan.truth
    if cscan.tissue is not None and ilm_depth(scene, point[None])[0] > 0:
        truth = cscan.tissue
    fu, _, fw = truth.world_to_image(point[None])[0] / truth.voxel_size
    if not np.isfinite(fu):
        return -scene.scanner.T_world_scanner[:3, 2]
    return truth.direction[int(round(fu)), int(round(fw))]
