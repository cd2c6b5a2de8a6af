"""One calibration run of seed 001: N calibration volumes -> tips -> Levenberg-Marquardt
OCT -> robot map -> targets picked in a planning volume -> (dewarped) -> mapped -> reached ->
one volume per target -> errors in the layout of Tables I and II.

Every tip source of the scenario ("manual": an annotator, "automatic": ``octreg.needle``) is
a separate pass, as in seed 001: its own map from its own calibration tips, its own targeting
moves, its final tips found the same way. Errors are those of the paper (image space, the
found tip against the picked voxel) plus two from the simulator's truth: ``exact_tip`` (the
true displayed tip against the voxel, no annotation error) and ``true`` (the physical distance
between the needle's outermost point and the point the picked voxel images). In the retina
with dewarping on, one more manual pass without it measures what dewarping removes.

The pipeline sees the volumes, the voxel size, the device's display index, the encoder tips
and the picks; ``Shot.truth`` and ``Targets.world`` enter only ``evaluation``. result.json's
``mean_l2_um_true`` is the true error of the first tip source's pass (manual by default).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from octreg import AffineMap, TooFewPointsError, cscan_surface, dewarp, fit_affine_lm, local_surface
from octreg.calibration import MODELS
from octreg.refraction import OCT_BEAM
from sim.frames import apply as _apply

from ..io import versions
from ..record import NullRecorder
from .acquire import CalibRig, Shot, calibration_goals
from .evaluation import detection_errors, error_table, target_errors
from .schema import CalibrationScenario
from .specs import CalibrationSpecs, resolve
from .targets import Targets, pick_targets

SURFACE_NEIGHBOURS = 48      # segmented surface points per local plane (dewarping)


@dataclass(frozen=True)
class Pass:
    """One targeting pass: label (its key in the tables), the tip source whose map it moves
    with and whose tips it finds, dewarp (goals dewarped below the surface), and its shots:
    one Shot per target (empty until run)."""

    label: str
    source: str
    dewarp: bool
    shots: tuple[Shot, ...] = ()


@dataclass
class CalibOutput:
    """figures: the result.json content; calibration: the calibration Shot list; passes:
    label -> Pass (with its target Shots); targets: the picks; planning_bscan: (V, U) uint8."""

    figures: dict
    calibration: list
    passes: dict
    targets: Targets
    planning_bscan: np.ndarray
    maps: dict = field(default_factory=dict)


def run_calibration(scn: CalibrationScenario, recorder=None,
                    progress: Callable[[str], None] = lambda msg: None) -> CalibOutput:
    """Simulate the whole seed-001 procedure for one scenario."""
    specs = resolve(scn)
    recorder = recorder or NullRecorder()
    t0 = time.perf_counter()
    rig = CalibRig(specs)
    sources = specs.tips.sources
    shots = []
    for i, goal in enumerate(calibration_goals(rig.scene, specs.band, rig.rng["plan"])):
        progress(f"calibration volume {i + 1}/{specs.band.n_points}")
        shots.append(rig.shoot(goal, sources))
    t_cal = time.perf_counter()
    maps = {s: fit_map(shots, s, specs.band.model) for s in sources}
    rig.retract()
    planning = rig.image()
    targets = pick_targets(rig.scene, planning, specs.target, rig.rng["pick"])
    plan = _passes(specs, targets)
    goals = _pass_goals(plan, targets, planning.volume, rig)
    planning_bscan = np.ascontiguousarray(planning.volume[:, :, planning.volume.shape[2] // 2].T)
    del planning
    passes = {}
    for p in plan:
        # robot base -> world: the controller's own frame change (encoders are in base)
        world = _apply(rig.scene.T_world_base, maps[p.source].apply(goals[p.dewarp]))
        passes[p.label] = _reach(rig, p, world, progress)
    timings = {"calibration": t_cal - t0, "targeting": time.perf_counter() - t_cal}
    figures = _figures(scn, rig, shots, maps, targets, passes, timings)
    out = CalibOutput(figures, shots, passes, targets, planning_bscan, maps)
    _record(recorder, rig, out)
    return out


def fit_map(shots: list[Shot], source: str, model: str) -> AffineMap:
    """The OCT -> robot map from the tips of ``source`` and the encoder tips (shots where the
    tip was not found are left out)."""
    oct_pts = np.array([s.tips[source] for s in shots])
    robot = np.array([s.encoder for s in shots])
    ok = np.isfinite(oct_pts).all(axis=1)
    need = MODELS[model]
    if ok.sum() < need:
        raise TooFewPointsError(
            f"calibration ({source} tips): expected >= {need} volumes with a tip found, got "
            f"{int(ok.sum())} of {len(shots)}")
    return fit_affine_lm(oct_pts[ok], robot[ok], model=model)


def goals_oct(targets: Targets, surface: np.ndarray | None, rig: CalibRig,
              on: bool) -> np.ndarray:
    """(K, 3) oct-frame goals [m]: the picks, dewarped where below the surface (eqs. 3-4 of
    seed 001) when ``on``; air above, n_tissue below, the device's display index."""
    goals = targets.image.copy()
    below = targets.below_surface
    if not on or not below.any():
        return goals
    planes = local_surface(surface, goals[below], OCT_BEAM, k=SURFACE_NEIGHBOURS)
    goals[below] = dewarp(goals[below], planes.points, planes.normals, OCT_BEAM, 1.0,
                          rig.specs.refraction.n_tissue, rig.scene.scanner.n_display)
    return goals


def _pass_goals(plan: list[Pass], targets: Targets, volume: np.ndarray,
                rig: CalibRig) -> dict[bool, np.ndarray]:
    """dewarp -> (K, 3) oct-frame goals [m] (``goals_oct``) for each dewarp setting in
    ``plan``; the surface is segmented in the planning ``volume`` (U, V, W) only when a pass
    dewarps targets below it."""
    settings = {p.dewarp for p in plan}
    used = True in settings and targets.below_surface.any()
    surface = _surface(volume, rig.voxel, rig.specs.tips.threshold) if used else None
    return {on: goals_oct(targets, surface, rig, on) for on in settings}


def _reach(rig: CalibRig, p: Pass, world: np.ndarray,
           progress: Callable[[str], None]) -> Pass:
    """``p`` with its shots: each of the (K, 3) world goals [m] reached from the base position
    and imaged, the tip found by ``p.source``."""
    shots = []
    for k, g in enumerate(world):
        progress(f"{p.label}: target {k + 1}/{len(world)}")
        rig.retract()
        shots.append(rig.shoot(g, (p.source,)))
    return replace(p, shots=tuple(shots))


def _surface(volume: np.ndarray, voxel: np.ndarray, threshold: int) -> np.ndarray:
    """Segmented retina surface (K, 3) [m] of the planning volume: the first bright voxel of
    every A-scan, less those more than 5 voxels off the median depth (speckle in the air)."""
    pts = cscan_surface(volume, voxel, threshold)
    depth = pts[:, 1]
    return pts[np.abs(depth - np.median(depth)) <= 5 * voxel[1] + _spread(depth)]


def _spread(depth: np.ndarray) -> float:
    """Robust spread of surface depths [m]: 3 x 1.4826 MAD (a tilted or curved patch)."""
    return 3.0 * 1.4826 * float(np.median(np.abs(depth - np.median(depth))))


def _passes(specs: CalibrationSpecs, targets: Targets) -> list[Pass]:
    """Every targeting pass, shots not yet taken: one per tip source, and with dewarping on
    and targets below the surface, the first source's without it."""
    dewarp_on, sources = specs.refraction.dewarp, specs.tips.sources
    out = [Pass(s, s, dewarp_on) for s in sources]
    if dewarp_on and targets.below_surface.any():
        source = sources[0]
        out.append(Pass(f"{source}_no_dewarp", source, False))
    return out


def _errors(shots: list[Shot], source: str, targets: Targets,
            T_world_oct: np.ndarray) -> dict[str, np.ndarray]:
    """The pass's (K, 3) errors [m] (``evaluation.target_errors``)."""
    return target_errors(np.array([s.tips[source] for s in shots]),
                         np.array([s.truth.top_displayed for s in shots]),
                         np.array([s.truth.top_world for s in shots]), targets, T_world_oct)


def _figures(scn, rig, shots, maps, targets, passes, timings) -> dict:
    voxel = rig.voxel
    tables, true = {}, {}
    for label, p in passes.items():
        err = _errors(p.shots, p.source, targets, rig.scene.T_world_oct)
        tables[label] = error_table(err["found"], voxel)
        tables[f"{label}_exact_tip"] = error_table(err["exact_tip"], voxel)
        true[label] = error_table(err["true"], voxel)
    f = {"scenario": scn.model_dump(mode="json"), "target": scn.target.name,
         "n_calibration_points": len(shots), "voxel_um": (voxel * 1e6).tolist(),
         "calibration": {s: _map_figures(m) for s, m in maps.items()},
         "tables": tables, "true": true, "n_volumes": rig.volumes,
         "servo_error_um_max": 1e6 * max(s.servo_error for s in shots + _pass_shots(passes)),
         "timings_s": timings, "versions": versions()}
    if "automatic" in scn.tips.sources:
        all_shots = shots + list(passes["automatic"].shots)
        f["detection"] = detection_errors(np.array([s.tips["automatic"] for s in all_shots]),
                                          np.array([s.truth.top_displayed for s in all_shots]))
    for s in scn.tips.sources:
        f[f"mean_l2_um_{s}"] = tables[s]["mean_um"][3]
        f[f"rmse_um_{s}"] = tables[s]["rmse_um"][3]
        f[f"mean_l2_um_true_{s}"] = true[s]["mean_um"][3]
    f["mean_l2_um_true"] = true[scn.tips.sources[0]]["mean_um"][3]
    no_dewarp = [p for p in passes.values() if not p.dewarp and passes[p.source].dewarp]
    if no_dewarp:
        label_off, label_on = no_dewarp[0].label, no_dewarp[0].source
        off, on = tables[label_off]["mean_um"][3], tables[label_on]["mean_um"][3]
        f["dewarping"] = {"mean_l2_um_off": off, "mean_l2_um_on": on, "removed_um": off - on,
                          "true_mean_l2_um_off": true[label_off]["mean_um"][3],
                          "true_mean_l2_um_on": true[label_on]["mean_um"][3]}
    return f


def _pass_shots(passes: dict[str, Pass]) -> list[Shot]:
    """The target Shots of every pass, in pass order."""
    return [s for p in passes.values() for s in p.shots]


def _map_figures(m: AffineMap) -> dict:
    return {"model": m.model, "rmse_um": m.rmse * 1e6, "residuals_um": m.residuals * 1e6,
            "condition": m.condition, "A": m.A, "t_mm": m.t * 1e3}


def _record(rec, rig: CalibRig, out: CalibOutput) -> None:
    """B-scans of every volume, tips found and true, calibration points in the robot frame
    (encoder and mapped), targets against the reached tips, per-target L2 as scalars."""
    if not rec.enabled:
        return
    rec.image("/oct/bscan/planning", out.planning_bscan)
    for i, s in enumerate(out.calibration):
        rec.image(f"/oct/bscan/calibration_{i:02d}", s.bscan)
        _volume_step(rec, rig.voxel, i, s)
    enc = np.array([s.encoder for s in out.calibration])
    rec.points("/robot/calibration/encoder", enc, color=(255, 255, 255), radius=8e-6)
    for source, m in out.maps.items():
        tips = np.array([s.tips[source] for s in out.calibration])
        rec.points(f"/oct/calibration/{source}", tips, color=_COLOURS[source], radius=8e-6)
        rec.points(f"/robot/calibration/mapped_{source}", m.apply(np.nan_to_num(tips)),
                   color=_COLOURS[source], radius=8e-6)
    rec.points("/oct/calibration/true", np.array([s.truth.top_displayed for s in
                                                  out.calibration]), color=(60, 255, 120),
               radius=8e-6)
    rec.points("/oct/targets", out.targets.image, color=(255, 60, 200), radius=10e-6)
    for label, p in out.passes.items():
        rec.points(f"/oct/reached/{label}", np.array([s.truth.top_displayed for s in p.shots]),
                   color=_COLOURS[p.source], radius=10e-6)
        for k, (s, l2) in enumerate(zip(p.shots, out.figures["tables"][label]["l2_um"])):
            rec.image(f"/oct/bscan/{label}_{k:02d}", s.bscan)
            rec.scalar(f"/metrics/{label}/l2_um", l2, k)
    rec.text("/summary", summary_markdown(out.figures))


_COLOURS = {"manual": (80, 200, 255), "automatic": (255, 180, 60)}
_TRUE = (60, 255, 120)


def _volume_step(rec, voxel: np.ndarray, i: int, shot) -> None:
    """Calibration volume i on the ``calibration`` timeline: its B-scan through the true tip
    with the tips found (per source) and the true one marked in pixels (u, v)."""
    rec.indexed("/oct/calibration_volume", "calibration", i, "image", image=shot.bscan)
    tips = {**shot.tips, "true": shot.truth.top_displayed}
    for source, tip in tips.items():
        if np.isfinite(tip).all():
            rec.indexed(f"/oct/calibration_volume/{source}", "calibration", i, "points2d",
                        points=[tip[:2] / voxel[:2] + 0.5],
                        color=_COLOURS.get(source, _TRUE))


def summary_markdown(f: dict) -> str:
    """A few lines for the recording and the console."""
    lines = [f"# {f['scenario']['name']}"]
    for label, t in f["tables"].items():
        if not label.endswith("_exact_tip"):
            lines.append(f"- {label}: mean L2 {t['mean_um'][3]:.1f} µm, RMSE "
                         f"{t['rmse_um'][3]:.1f} ± {t['std_um'][3]:.1f} µm (n = {t['n']})")
    return "\n".join(lines)
