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
from ..registration.specs import resolve as resolve_registration
from ..seeds import DOMAINS, streams
from .aim import Aims, aims_of, instrument_axes
from .evaluate import mapping_errors, site_row, summary
from .pick import Picks, displayed, pick
from .reach import reach
from .recording import record_targeting
from .sites import Sites, at_diagnosis, at_surgery, intended, sites_of, tool_axes
from .specs import resolve

UM, MM = 1e-6, 1e-3
STREAMS = ("pick", "reach", "physio")
DOMAIN = DOMAINS["targeting"]    # the targeting runs' streams, apart from the registration's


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
    acquirer, recorder = acquirer or Acquirer(), recorder or NullRecorder()
    spec = resolve(scn)
    sites, specs = sites_of(spec), resolve_registration(scn)
    scene = acquirer.scene(specs)
    _check_robot(scene)                                      # before any simulation
    _check_sites(sites, specs.oct.field)
    reg = run(scn, acquirer, recorder, specs)
    ctx = reg.context
    rngs = streams(scn.seed, STREAMS, domain=DOMAIN)
    truth = _truth(sites, ctx, scene)                                   # evaluation only
    picks = pick(ctx.oct_cloud, ctx.scale, truth.shown, rngs["pick"], spec.pick_noise)
    drawn = draw_robot_error(ctx.specs.motion.error, scene.rig,
                             streams(scn.seed, SCAN_STREAMS)["robot"])   # the scan's robot
    mapped = _mapped(spec.registration, reg, picks, scene)
    aims = aims_of(mapped, instrument_axes(scene, mapped, None if drawn is None else drawn.kin),
                   sites.standoff, spec.approach)
    motion = eye_motion(scene, ctx.specs, rngs["physio"])
    judged = _judged(truth, picks, aims, ctx)                          # evaluation only
    rows, tracks = [], []
    for k, name in enumerate(sites.names):
        progress(f"site {name} ({k + 1}/{len(sites.names)})")
        r = reach(scene, aims.aims[k], aims.pre[k], spec, rngs["reach"],
                  ctx.specs.motion.mode, drawn, motion)
        rows.append(_row(sites, k, scene, r, truth, judged)
                    | {"servo_residual_um": float(np.linalg.norm(r.measured - aims.aims[k]))
                       / UM})
        tracks.append(r.positions)
    figures = reg.figures | summary(rows) | {"targeting_registration": spec.registration,
                                             "sites": rows}
    out = TargetingOutput(figures, reg, sites, picks, aims, truth.targets,
                          np.array([t[-1] for t in tracks]), truth.shown)
    record_targeting(recorder, out, tracks)
    return out


@dataclass(frozen=True)
class _Truth:
    """The sites (K, 3) world [m] at the diagnostic OCT and at surgery (rest pose), where the
    OCT displays them (oct frame), the instrument's true axes at them and the intended tips."""

    diagnosis: np.ndarray
    surgery: np.ndarray
    shown: np.ndarray
    axes: np.ndarray
    targets: np.ndarray


def _truth(sites: Sites, ctx, scene) -> _Truth:
    oct_eye = ctx.specs.oct.eye or scene.eye
    diagnosis = at_diagnosis(sites, oct_eye, scene.T_world_eye)
    surgery = at_surgery(sites, oct_eye, scene.eye, scene.T_world_eye)
    axes = _true_axes(scene, surgery)
    return _Truth(diagnosis, surgery, displayed(ctx.oct_cloud.cscan, diagnosis), axes,
                  intended(surgery, axes, sites.standoff))


def _check_sites(sites: Sites, field: float) -> None:
    """ConfigurationError for sites outside the diagnostic OCT's field (``field`` [m] wide at
    the fovea), before anything is simulated."""
    out = [n for n, xy in zip(sites.names, sites.xy) if np.abs(xy).max() > field / 2]
    if out:
        raise ConfigurationError(f"targeting.sites: expected sites within the diagnostic OCT's "
                                 f"field (|x|, |y| <= {field / 2e-3:.2f} mm about the fovea, "
                                 f"oct.field_mm = {field * 1e3:.1f}), got {', '.join(out)} "
                                 f"outside it")


def _check_robot(scene) -> None:
    """Seed 001's servo law runs on a fixed eye: SHER cannot target a mobile one here."""
    if scene.rcm_world is None and scene.mobile is not None:
        raise ConfigurationError("targeting: expected a fixed eye for SHER (seed 001's servo "
                                 "law does not move the eye's body), got a mobile eye "
                                 "(eye.mobile, or heartbeat/breathing in world 'in_vivo'); "
                                 "set eye.mobile = false or use robot.name = \"rcm4dof\"")


def _mapped(mode: str, reg: RunOutput, picks: Picks, scene) -> np.ndarray:
    """(K, 3) the picks in the robot's measured frame [m]: through the registration, or
    ("exact", an error-budget row) where the picked voxels truly are at surgery."""
    if mode == "measured":
        return reg.result.map_points(picks.points)
    ctx = reg.context
    moved = None if ctx.specs.oct.eye is None else (ctx.specs.oct.eye, scene.eye,
                                                    scene.T_world_eye)
    truth = carried(true_positions(ctx.oct_cloud.cscan, picks.pixels), moved)
    return in_frame(ctx.frame, apply(ctx.surgery.T_moved, truth))


def _true_axes(scene, points: np.ndarray) -> np.ndarray:
    """(K, 3) the instrument's true axes at the sites: from the RCM, or the probe's at home."""
    rig, home = scene.rig, np.array([scene.rig.spec.home], dtype=float)
    return tool_axes(points, scene.rcm_world,
                     lambda: rig.true_tip(mujoco.MjData(scene.model), home)[1][0])


def _judged(truth: _Truth, picks: Picks, aims: Aims, ctx) -> tuple[np.ndarray, np.ndarray]:
    """(pick errors, mapping errors) (K,) [m]: each pick's voxel, where it truly is, from the
    site; each mapped pick from the site's true place (the scan's mean eye pose, the robot's
    measured frame)."""
    picked = true_positions(ctx.oct_cloud.cscan, picks.pixels)
    sites = apply(ctx.surgery.T_moved, truth.surgery)
    return (np.linalg.norm(picked - truth.diagnosis, axis=1),
            mapping_errors(aims.mapped, sites, ctx.frame))


def _row(sites: Sites, k: int, scene, r, truth: _Truth, judged) -> dict:
    """Site k's table row: what it is, how it was reached (``evaluate.site_row``), and its
    pick and mapping errors (``_judged``)."""
    return {"name": sites.names[k], "x_mm": float(sites.xy[k, 0]) / MM,
            "y_mm": float(sites.xy[k, 1]) / MM, "standoff_mm": float(sites.standoff[k]) / MM,
            **site_row(scene, r, truth.targets[k], truth.axes[k]),
            "pick_error_um": float(judged[0][k]) / UM,
            "mapping_error_um": float(judged[1][k]) / UM}
