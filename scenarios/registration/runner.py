"""One registration run: scenario -> resolved specs -> simulated acquisitions -> annotations ->
octreg.register -> figures (paper-style and, from the simulator's truth, exact).

The pipeline gets what a rig would have: the segmented OCT surface, the iiOCT cloud from
measured tip poses and M-scan distances, and landmarks and fiducials picked in each cloud by
the simulated annotator (``annotator``). The iiOCT side of MFME and CD comes from the
evaluation reference (``evaluation.reference``): by default the dense T1 S1 grid scan that seed
000 derives every trajectory from, a measured cloud like the others. Truth enters only through
``annotator`` and ``evaluation``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from octreg import (
    PipelineResult,
    SurfaceCloud,
    chamfer_distance,
    detect_landmarks,
    fit_sphere,
    nearest_distances,
    overlap_radius,
    register,
    register_with,
)
from sim.eye_body import eye_figures
from sim.frames import apply
from sim.scene import world_truth

from ..io import versions
from ..record import NullRecorder
from ..seeds import streams
from .acquire import STREAMS, Acquirer, IioctCloud
from .annotator import annotate_iioct, annotate_oct
from .evaluation import (
    annotation_figures,
    eye_motion_rms,
    eye_pose,
    floor_figures,
    floor_points,
    in_frame,
    measured_frame,
    segmentation_figures,
    truth_figures,
)
from .field import fiducial_scale, known_distances, rescaled
from .methods import call_with_timeout
from .recording import record_run
from .schema import Scenario
from .specs import resolve

LEFT_BEHIND = 100e-6     # [m] a registered OCT point this far from every iiOCT point


@dataclass(frozen=True)
class RunOutput:
    """figures: the result.json content; distances: (N,) distance [m] of every registered OCT
    point to the nearest iiOCT reference point, in the source's order (paired across CC
    off/on); in_crop: (N,) those inside the Chamfer crop (Fig. 7); target_points,
    reference_points: the run's iiOCT cloud and the evaluation reference (M, 3) [m];
    crop_axis: (2,) x, y of the crop's axis [m] (the annotated iiOCT fovea); target_landmarks:
    the iiOCT cloud's landmarks the registration aligned to; context: what a run built on
    this one (``scenarios.targeting``) needs of it (``RunContext``)."""

    figures: dict
    distances: np.ndarray
    in_crop: np.ndarray
    result: PipelineResult
    target_points: np.ndarray
    reference_points: np.ndarray
    crop_axis: np.ndarray
    target_landmarks: object = None
    context: "RunContext | None" = None


@dataclass(frozen=True, eq=False)
class RunContext:
    """specs: the run's resolved specs; oct_cloud: the segmented OCT; scale (3,): the z-up
    factors its source cloud was scaled by; target_cloud, reference: the iiOCT clouds; frame
    (4, 4) T_measured_world of the robot's measured frame (None: an exact robot; truth, for
    the evaluation only); surgery: the eye during the scan (``Surgery``, truth)."""

    specs: object
    oct_cloud: object
    scale: np.ndarray
    target_cloud: IioctCloud
    reference: IioctCloud
    frame: np.ndarray | None
    surgery: "Surgery"


def run(scn: Scenario, acquirer: Acquirer | None = None, recorder=None,
        specs=None) -> RunOutput:
    """Simulate and register one scenario (``specs``: its ``resolve``d specs, if the caller
    has them already)."""
    specs = specs or resolve(scn)
    acquirer = acquirer or Acquirer()
    recorder = recorder or NullRecorder()
    t0 = time.perf_counter()
    oct_cloud = acquirer.oct(specs)
    target_cloud, acquisition_s = acquirer.iioct(specs)
    reference = (acquirer.dense_grid(specs) if specs.evaluation.reference == "dense_grid"
                 else target_cloud)
    sim_s = time.perf_counter() - t0
    scene = acquirer.scene(specs)
    # with a robot error the iiOCT clouds are measured in the robot's frame, where the
    # annotator sees the eye's features (evaluation: ``measured_frame``)
    frame = measured_frame(reference) if specs.motion.error is not None else None
    at = _surgery(scene, target_cloud)
    source, target = _annotate(specs, acquirer, oct_cloud, target_cloud, reference, frame, at)
    scale = _field_scale(specs, source, oct_cloud, scene.truth)
    res = registered(specs, rescaled(source, scale), target)
    t0 = time.perf_counter()
    distances, in_crop, crop_radius = _distances(res, target.landmarks.fovea, reference.points)
    evaluation = _reference_figures(specs, res, target.landmarks.fovea, reference, crop_radius)
    evaluation |= _shape_figures(res, distances, in_crop)
    oct_truth = acquirer.oct_truth(specs)            # the eye at the diagnostic OCT
    # the registration maps into the robot's measured frame: judge it there
    evaluation |= truth_figures(res, at.truth, oct_cloud.cscan, scale, frame, oct_truth,
                                scan=target_cloud.scan, T_mean=at.T_world_eye)
    evaluation |= _floor_figures(specs, acquirer, oct_cloud, reference, crop_radius,
                                 target.landmarks.fovea, frame, at)
    evaluation |= annotation_figures(source, target, at.truth, oct_cloud.cscan, frame,
                                     oct_truth)
    evaluation |= _robot_figures(frame, reference)
    evaluation |= _eye_figures(scene, target_cloud, at)
    figures = _figures(scn, res, oct_cloud, target_cloud, acquisition_s, sim_s)
    figures["oct_field_scale"] = scale[:2].tolist()
    figures["timings_s"]["evaluation"] = time.perf_counter() - t0
    figures |= evaluation
    context = RunContext(specs, oct_cloud, scale, target_cloud, reference, frame, at)
    out = RunOutput(figures, distances, in_crop, res, target.points, reference.points,
                    target.landmarks.fovea[:2].copy(), target.landmarks, context)
    record_run(recorder, scene, scn.name, oct_cloud, target_cloud, reference, out,
               specs.recording)
    return out


def registered(specs, source: SurfaceCloud, target: SurfaceCloud) -> PipelineResult:
    """The run's registration: seed 000's pipeline or the plugin of ``pipeline.method``, under
    ``pipeline.timeout_s`` (``methods``)."""
    m = specs.method
    if m.function is None:
        work = lambda: register(source, target, specs.pipeline)           # noqa: E731
    else:
        work = lambda: register_with(m.function, source, target, m.arguments,  # noqa: E731
                                     name=m.name)
    return call_with_timeout(work, m.timeout, m.name)


@dataclass(frozen=True, eq=False)
class Surgery:
    """The eye where the run's iiOCT scan saw it: T_world_eye (4, 4) its mean pose over the
    scan (``eye_pose``; the rest pose for a fixed eye), T_moved (4, 4) that pose against the
    rest pose (world), truth the scene's EyeTruth carried there (world)."""

    T_world_eye: np.ndarray
    T_moved: np.ndarray
    truth: object


def _surgery(scene, target_cloud: IioctCloud) -> Surgery:
    T = eye_pose(target_cloud.scan, scene.T_world_eye)
    if T is scene.T_world_eye:
        return Surgery(T, np.eye(4), scene.truth)
    moved = T @ np.linalg.inv(scene.T_world_eye)
    return Surgery(T, moved, world_truth(scene.truth, moved))


def _annotate(specs, acquirer: Acquirer, oct_cloud, target_cloud: IioctCloud,
              reference: IioctCloud, frame, at: Surgery):
    """(source, target) annotated clouds; the OCT's annotations made once per OCT."""
    scene, oct_truth = acquirer.scene(specs), acquirer.oct_truth(specs)
    rngs = streams(specs.seed, STREAMS)
    source = acquirer.memo(
        ("annotate_oct", specs.annotator, specs.scene, specs.oct, specs.seed),
        lambda: annotate_oct(specs.annotator, oct_truth, oct_cloud, rngs["annotate_oct"],
                             eye=scene.eye if specs.oct.eye is None else specs.oct.eye,
                             T_world_eye=scene.T_world_eye))
    target = annotate_iioct(specs.annotator, at.truth, target_cloud, reference,
                            rngs["annotate_iioct"], eye=scene.eye,
                            T_world_eye=at.T_world_eye, T_measured_world=frame)
    if specs.annotator.landmarks == "auto":
        wire = scene.eye.fovea_is_wire
        source = acquirer.memo(("auto_oct", specs.annotator, specs.scene, specs.oct,
                                specs.seed), lambda: detected(source, wire))
        target = detected(target, wire)
    return source, target


def detected(cloud: SurfaceCloud, wire: bool) -> SurfaceCloud:
    """``cloud`` with its fovea and ONH found in its points (``octreg.detect_landmarks``; the
    central wire's middle as the fovea of an eye whose fovea is a wire), its fiducials kept."""
    found = detect_landmarks(cloud.points, fovea="wire" if wire else "pit")
    return SurfaceCloud(cloud.points, found, cloud.fiducials)


def status(figures: dict) -> str:
    """"ok", or what went wrong that still left a registration to measure."""
    icp = figures["icp"]["status"]
    return "ok" if icp == "ok" else f"ICP stopped early, pose kept: {icp}"


def _distances(res: PipelineResult, fovea: np.ndarray, reference: np.ndarray):
    """(distances (N,), in_crop (N,), crop radius [m]): the nearest reference distance [m] of
    every registered OCT point, whether it lies inside the Chamfer crop (the z-parallel
    cylinder through the annotated iiOCT fovea), and the crop's radius."""
    axis = fovea[:2]
    radius = overlap_radius(res.registered, reference, axis)
    in_crop = np.linalg.norm(res.registered[:, :2] - axis, axis=1) <= radius
    return nearest_distances(res.registered, reference), in_crop, radius


def _reference_figures(specs, res: PipelineResult, fovea: np.ndarray, reference: IioctCloud,
                       crop_radius: float) -> dict:
    """cd_um: eq. 8 against the evaluation reference in its crop (the pipeline's own figure,
    against the run's cloud, is cd_um_trajectory); the reference and the crop radius."""
    own = specs.evaluation.reference == "trajectory"
    crop = crop_radius if crop_radius > 0 else "auto"        # "auto" explains an empty overlap
    cd = res.chamfer if own else chamfer_distance(res.registered, reference.points, crop,
                                                   axis_xy=fovea[:2])
    return {"cd_um": cd * 1e6, "cd_um_trajectory": res.chamfer * 1e6,
            "evaluation_reference": specs.evaluation.reference,
            "n_reference_points": int(len(reference.points)),
            "crop_radius_mm": crop_radius * 1e3}


def _field_scale(specs, source, oct_cloud, eye_truth) -> np.ndarray:
    """(3,) z-up factors the OCT cloud is scaled by: 1 at the device's nominal voxel size, or
    seed 000's estimate from the annotated fiducials and the phantom's known distances."""
    if specs.oct.field_estimate == "nominal":
        return np.ones(3)
    return fiducial_scale(source, oct_cloud.cscan.voxel_size, known_distances(eye_truth.fiducials))


def _floor_figures(specs, acquirer: Acquirer, oct_cloud, reference: IioctCloud,
                   crop_radius: float, fovea: np.ndarray, frame, at: Surgery) -> dict:
    """The floors under the figures (evaluation only): cd_floor_um in the run's crop (the OCT's
    true surface points carried to the eye at surgery, made once per OCT, then moved with the
    eye) and the segmentation error of the OCT surface."""
    scene = acquirer.scene(specs)
    moved = None if specs.oct.eye is None else (specs.oct.eye, scene.eye, scene.T_world_eye)
    key = (specs.scene, specs.oct, specs.seed)
    floor = acquirer.memo(("floor",) + key,
                          lambda: floor_points(oct_cloud.cscan, oct_cloud.pixels, moved))
    crop = crop_radius if crop_radius > 0 else "auto"
    placed = floor if np.array_equal(at.T_moved, np.eye(4)) else \
        apply(at.T_moved, floor)
    return (floor_figures(placed, reference.points, crop, fovea[:2], frame)
            | acquirer.memo(("segmentation",) + key,
                            lambda: segmentation_figures(oct_cloud.cscan, oct_cloud.pixels)))


def _eye_figures(scene, target_cloud: IioctCloud, at: Surgery) -> dict:
    """The robot and the eye during the run's scan (``sim.eye_body.eye_figures``): the largest
    RCM-port distance (NaN without a trocar), the eye's largest rotation, the servo's tracking
    error, and the smear of the iiOCT cloud by the eye's motion (``eye_motion_rms``)."""
    f = eye_figures(target_cloud.scan.motion, scene.mobile)
    return {"rcm_deviation_max_um": f.rcm_deviation_max_um,
            "eye_rotation_max_deg": f.eye_rotation_max_deg,
            "tracking_error_rms_um": f.tracking_error_rms_um,
            "eye_motion_rms_um": eye_motion_rms(target_cloud.scan, at.T_world_eye) * 1e6}


def _robot_figures(frame, reference: IioctCloud) -> dict:
    """How far the robot's measured frame is from the world at the scanned retina (the rigid
    part: robot_frame_offset_um, at the reference's centroid) and what is left of its error
    after it (robot_nonrigid_rms_um: the measured iiOCT points against their exact hits
    mapped into that frame, RMS, the fibre's noise included); NaN with an exact robot."""
    if frame is None:
        return {"robot_frame_offset_um": float("nan"), "robot_nonrigid_rms_um": float("nan")}
    truth = reference.scan.mscan.truth.points[reference.valid]
    left = reference.points - in_frame(frame, truth)
    centre = truth.mean(axis=0, keepdims=True)
    offset = np.linalg.norm(in_frame(frame, centre) - centre)
    return {"robot_frame_offset_um": float(offset) * 1e6,
            "robot_nonrigid_rms_um": float(np.sqrt(np.mean(np.sum(left ** 2, axis=1)))) * 1e6}


def _figures(scn, res, oct_cloud, target, acquisition_s, sim_s) -> dict:
    return {
        "scenario": scn.model_dump(mode="json"),
        "world": scn.world,
        "radius_iioct_mm": res.sphere_target.radius * 1e3,
        "radius_oct_before_cc_mm": res.sphere_source.radius * 1e3,
        "radius_oct_after_cc_mm": res.sphere_corrected.radius * 1e3,
        "mfme_um": res.mfme * 1e6,
        "n_iioct_points": int(len(target.points)),
        "n_iioct_dropouts": int((~target.valid).sum()),
        "n_oct_points": int(len(oct_cloud.points)),
        "acquisition_time_s": acquisition_s,
        "method": res.method,
        "landmarks": scn.pipeline.landmarks,
        "icp": _icp_figures(res),
        "cpd": _cpd_figures(res),
        "timings_s": {"simulation": sim_s, **res.timings_s},
        "versions": versions(),
    }


def _icp_figures(res: PipelineResult) -> dict:
    """ICP outcome; for a CPD or plugin run only its status."""
    if res.icp is None:
        return {"status": "ok"}
    return {"fitness": res.icp.fitness, "rmse_um": res.icp.rmse * 1e6,
            "iterations": res.icp.iterations, "condition_number": res.icp.condition_number,
            "status": res.icp.status}


def _shape_figures(res: PipelineResult, distances: np.ndarray, in_crop: np.ndarray) -> dict:
    """What Fig. 8 of seed 000 shows of a registration: the curvature left (sphere radius of
    the registered cloud) and the share of registered points inside the Chamfer crop left
    behind, farther than LEFT_BEHIND from every iiOCT point."""
    inside = distances[in_crop]
    # a rigid pose keeps the corrected cloud's sphere; only a nonrigid one needs a new fit
    radius = res.sphere_corrected.radius if res.nonrigid is None else \
        fit_sphere(res.registered).radius
    return {"radius_registered_mm": radius * 1e3,
            "left_behind_share": float(np.mean(inside > LEFT_BEHIND)) if len(inside) else
            float("nan")}


def _cpd_figures(res: PipelineResult) -> dict | None:
    """CPD outcome: iterations, convergence, final sigma, nodes, largest displacement, and the
    discontinuities of Fig. 8c: the 99th percentile over the nodes of the displacement
    difference to the nearest node (a smooth field: small; nodes left behind: up to the
    whole correction)."""
    if res.cpd is None:
        return None
    nodes, d = res.nonrigid.nodes, res.cpd.displacement
    _, nearest = cKDTree(nodes).query(nodes, k=2)
    jump = np.linalg.norm(d - d[nearest[:, 1]], axis=1)
    return {"iterations": res.cpd.iterations, "converged": res.cpd.converged,
            "sigma_um": float(np.sqrt(res.cpd.sigma2)) * 1e6, "n_nodes": int(len(nodes)),
            "max_displacement_um": float(np.linalg.norm(d, axis=1).max()) * 1e6,
            "jump_um_p99": float(np.percentile(jump, 99)) * 1e6}
