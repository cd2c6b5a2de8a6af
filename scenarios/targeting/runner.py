"""One targeting run: the scenario's registration (``scenarios.registration.runner.run``),
then every site picked in the diagnostic OCT, mapped into the robot's frame, reached, judged.

The rig's side sees what a real one would: the segmented OCT and the surgeon's picks in it,
the registration's map, its own encoders and nominal model (the scan's drawn robot error: the
same robot). Truth enters through ``sites`` and ``evaluate`` only, and through the one row
of an error budget that asks for it (``targeting.registration = "exact"``)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim.frames import apply

from ..errors import ConfigurationError
from ..record import NullRecorder
from ..registration.acquire import STREAMS as SCAN_STREAMS
from ..registration.acquire import Acquirer, draw_robot_error, eye_motion
from ..registration.evaluation import carried, in_frame, true_positions
from ..registration.runner import RunOutput, run
from ..seeds import streams
from .aim import Aims, aims_of, instrument_axes
from .evaluate import mapping_errors, site_row, summary
from .pick import Picks, displayed, pick
from .reach import reach
from .sites import Sites, at_diagnosis, at_surgery, intended, rcm_axes, sites_of
from .specs import resolve

UM, MM = 1e-6, 1e-3
STREAMS = ("pick", "reach", "physio")
DOMAIN = 2                        # the targeting runs' streams, apart from the registration's


@dataclass(frozen=True, eq=False)
class TargetingOutput:
    """figures: result.json (the registration's figures, the targeting summary, one row per
    site under "sites"); registration: the run it built on; sites, picks, aims; truth for the
    picture: targets (K, 3) intended tip positions, tips (K, 3) where the tips stopped and
    shown (K, 3) where the sites are displayed in the OCT (oct frame) [m]."""

    figures: dict
    registration: RunOutput
    sites: Sites
    picks: Picks
    aims: Aims
    targets: np.ndarray
    tips: np.ndarray
    shown: np.ndarray


def run_targeting(scn, acquirer: Acquirer | None = None, recorder=None,
                  progress=lambda msg: None) -> TargetingOutput:
    """Register, then pick, map, reach and judge every site of ``scn.targeting``."""
    acquirer = acquirer or Acquirer()
    reg = run(scn, acquirer, recorder or NullRecorder())
    ctx, spec = reg.context, resolve(scn)
    scene = acquirer.scene(ctx.specs)
    _check_robot(scene)
    rngs = streams(scn.seed, STREAMS, domain=DOMAIN)
    sites, oct_eye = sites_of(spec), ctx.specs.oct.eye or scene.eye
    diagnosis = at_diagnosis(sites, oct_eye, scene.T_world_eye)                      # truth
    surgery = at_surgery(sites, oct_eye, scene.eye, scene.T_world_eye)
    shown = displayed(ctx.oct_cloud.cscan, diagnosis)
    picks = pick(ctx.oct_cloud, ctx.scale, shown, rngs["pick"], spec.pick_noise)
    drawn = draw_robot_error(ctx.specs.motion.error, scene.rig,
                             streams(scn.seed, SCAN_STREAMS)["robot"])
    mapped = _mapped(spec.registration, reg, picks, oct_eye, scene)
    axes = instrument_axes(scene, mapped, None if drawn is None else drawn.kin)
    aims = aims_of(mapped, axes, sites.standoff, spec.approach)
    true_axes = _true_axes(scene, surgery)
    targets = intended(surgery, true_axes, sites.standoff)
    motion = eye_motion(scene, ctx.specs, rngs["physio"])
    map_err = mapping_errors(mapped, apply(ctx.surgery.T_moved, surgery), ctx.frame)
    pick_err = np.linalg.norm(true_positions(ctx.oct_cloud.cscan, picks.pixels) - diagnosis,
                              axis=1)
    rows, tips = [], []
    for k, name in enumerate(sites.names):
        progress(f"site {name} ({k + 1}/{len(sites.names)})")
        r = reach(scene, aims.aims[k], aims.pre[k], spec, rngs["reach"],
                  ctx.specs.motion.mode, drawn, motion)
        rows.append(_site(sites, k) | site_row(scene, r, targets[k], true_axes[k])
                    | {"pick_error_um": float(pick_err[k]) / UM,
                       "mapping_error_um": float(map_err[k]) / UM,
                       "servo_residual_um": float(np.linalg.norm(r.measured - aims.aims[k]))
                       / UM})
        tips.append(r.positions[-1])
    figures = reg.figures | summary(rows) | {"targeting_registration": spec.registration,
                                             "sites": rows}
    return TargetingOutput(figures, reg, sites, picks, aims, targets, np.array(tips), shown)


def _check_robot(scene) -> None:
    """Seed 001's servo law runs on a fixed eye: SHER cannot target a mobile one here."""
    if scene.rcm_world is None and scene.mobile is not None:
        raise ConfigurationError("targeting: expected a fixed eye for SHER (seed 001's servo "
                                 "law does not move the eye's body), got a mobile eye "
                                 "(eye.mobile, or heartbeat/breathing in world 'in_vivo'); "
                                 "set eye.mobile = false or use robot.name = \"rcm4dof\"")


def _mapped(mode: str, reg: RunOutput, picks: Picks, oct_eye, scene) -> np.ndarray:
    """(K, 3) the picks in the robot's measured frame [m]: through the registration, or
    ("exact", an error-budget row) where the picked voxels truly are at surgery."""
    if mode == "measured":
        return reg.result.map_points(picks.points)
    ctx = reg.context
    moved = None if ctx.specs.oct.eye is None else (oct_eye, scene.eye, scene.T_world_eye)
    truth = carried(true_positions(ctx.oct_cloud.cscan, picks.pixels), moved)
    return in_frame(ctx.frame, apply(ctx.surgery.T_moved, truth))


def _true_axes(scene, points: np.ndarray) -> np.ndarray:
    """(K, 3) the instrument's true axes at the sites: from the RCM, or the probe's at home."""
    if scene.rcm_world is not None:
        return rcm_axes(points, scene.rcm_world)
    rig = scene.rig
    axis = rig.true_tip(mujoco.MjData(scene.model), np.array([rig.spec.home]))[1][0]
    return np.broadcast_to(axis, points.shape).copy()


def _site(sites: Sites, k: int) -> dict:
    return {"name": sites.names[k], "x_mm": float(sites.xy[k, 0]) / MM,
            "y_mm": float(sites.xy[k, 1]) / MM, "standoff_mm": float(sites.standoff[k]) / MM}
