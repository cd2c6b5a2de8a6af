"""One registration run: scenario -> simulated acquisitions -> annotations -> octreg.register
-> figures (paper-style and, from the simulator's truth, exact).

The pipeline gets what a rig would have: the segmented OCT surface, the iiOCT cloud from
measured tip poses and M-scan distances, and landmarks and fiducials picked in each cloud by a
simulated annotator (the cloud point nearest to the true point plus Gaussian annotation noise,
as seed 000 picks them among measured points). The iiOCT side of MFME and CD comes from the
evaluation reference (``evaluation.reference``): by default the dense T1 S1 grid scan that seed
000 derives every trajectory from, a measured cloud like the others. Truth enters only the
true TRE.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from octreg import (CPDConfig, ICPConfig, Landmarks, PipelineResult, RegistrationConfig,
                    SurfaceCloud, chamfer_distance, fit_sphere, nearest_distances,
                    overlap_radius, register, to_zup)

from sim.eye_model import retina_mesh

from ..seeds import streams
from .acquire import Acquirer, IioctCloud, OctCloud
from .evaluation import true_fiducial_tre
from ..io import versions
from ..record import NullRecorder
from .schema import Scenario

LEFT_BEHIND = 100e-6     # [m] a registered OCT point this far from every iiOCT point


@dataclass(frozen=True)
class RunOutput:
    """figures: the result.json content; distances: (N,) distance [m] of every registered OCT
    point to the nearest iiOCT reference point, in the source's order (paired across CC
    off/on); in_crop: (N,) those inside the Chamfer crop (Fig. 7); target_points,
    reference_points: the run's iiOCT cloud and the evaluation reference (M, 3) [m];
    crop_axis: (2,) x, y of the crop's axis [m] (the annotated iiOCT fovea)."""

    figures: dict
    distances: np.ndarray
    in_crop: np.ndarray
    result: PipelineResult
    target_points: np.ndarray
    reference_points: np.ndarray
    crop_axis: np.ndarray


def run(scn: Scenario, acquirer: Acquirer | None = None, recorder=None) -> RunOutput:
    """Simulate and register one scenario."""
    acquirer = acquirer or Acquirer()
    recorder = recorder or NullRecorder()
    t0 = time.perf_counter()
    oct_cloud = acquirer.oct(scn)
    target_cloud, acquisition_s = acquirer.iioct(scn)
    reference = (acquirer.dense_grid(scn) if scn.evaluation.reference == "dense_grid"
                 else target_cloud)
    sim_s = time.perf_counter() - t0
    rngs = streams(scn.seed)
    source, target = _annotate(scn, oct_cloud, target_cloud, reference, acquirer, rngs)
    res = register(source, target, pipeline_config(scn))
    t0 = time.perf_counter()
    distances, in_crop, crop_radius = _distances(res, target.landmarks.fovea, reference.points)
    evaluation = _reference_figures(scn, res, target.landmarks.fovea, reference, crop_radius)
    evaluation |= _shape_figures(res, distances, in_crop)
    figures = _figures(scn, res, oct_cloud, target_cloud, acquirer, acquisition_s, sim_s)
    figures["timings_s"]["evaluation"] = time.perf_counter() - t0
    figures |= evaluation
    out = RunOutput(figures, distances, in_crop, res, target.points, reference.points,
                    target.landmarks.fovea[:2].copy())
    _record(recorder, acquirer, scn, oct_cloud, target_cloud, reference, out)
    return out


def pipeline_config(scn: Scenario) -> RegistrationConfig:
    """The octreg configuration of a scenario, in SI."""
    icp, cpd = scn.pipeline.icp, scn.pipeline.cpd
    coarse = None if icp.coarse_distance_um is None else icp.coarse_distance_um * 1e-6
    alpha = cpd.alpha_per_um2           # µm^-2 -> m^-2: alpha sigma^2 is dimensionless
    alpha = alpha * 1e12 if isinstance(alpha, float) else tuple(a * 1e12 for a in alpha)
    return RegistrationConfig(
        curvature_correction=scn.pipeline.curvature_correction, method=scn.pipeline.method,
        icp=ICPConfig(max_distance=icp.max_distance_um * 1e-6, max_iterations=icp.max_iterations,
                      relative_rmse=icp.relative_rmse, coarse_distance=coarse),
        cpd=CPDConfig(alpha=alpha, beta=cpd.beta_um * 1e-6, w=cpd.w,
                      spacing=cpd.spacing_um * 1e-6, max_iterations=cpd.max_iterations))


def _annotate(scn, oct_cloud: OctCloud, target: IioctCloud, reference: IioctCloud, acquirer,
              rngs):
    """Landmarks and fiducials picked by the simulated annotator: in the OCT cloud; on the
    iiOCT side the landmarks in the run's cloud (they drive the registration) and the
    fiducials in the evaluation reference (they only evaluate it)."""
    truth = acquirer.scene(scn).truth
    sigma = scn.oct.annotation_noise_um * 1e-6
    world = np.vstack([truth.fovea, truth.onh, truth.fiducials])
    in_oct = to_zup(oct_cloud.cscan.truth.world_to_image(world))
    picks_oct = _pick(oct_cloud.points, in_oct, sigma, rngs["annotate_oct"])
    landmarks = _pick(target.points, world[:2], sigma, rngs["annotate_iioct"])
    fiducials = _pick(reference.points, world[2:], sigma, rngs["annotate_iioct"])
    return (SurfaceCloud(oct_cloud.points, Landmarks(*picks_oct[:2]), picks_oct[2:]),
            SurfaceCloud(target.points, Landmarks(*landmarks), fiducials))


def _pick(cloud: np.ndarray, true_points: np.ndarray, sigma: float, rng) -> np.ndarray:
    """The cloud points nearest to true points displaced by N(0, sigma) (K, 3)."""
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return cloud[cKDTree(cloud).query(aimed)[1]]


def _distances(res: PipelineResult, fovea: np.ndarray, reference: np.ndarray):
    """(distances (N,), in_crop (N,), crop radius [m]): the nearest reference distance [m] of
    every registered OCT point, whether it lies inside the Chamfer crop (the z-parallel
    cylinder through the annotated iiOCT fovea), and the crop's radius."""
    axis = fovea[:2]
    radius = overlap_radius(res.registered, reference, axis)
    in_crop = np.linalg.norm(res.registered[:, :2] - axis, axis=1) <= radius
    return nearest_distances(res.registered, reference), in_crop, radius


def _reference_figures(scn, res: PipelineResult, fovea: np.ndarray, reference: IioctCloud,
                       crop_radius: float) -> dict:
    """cd_um: eq. 8 against the evaluation reference in its crop (the pipeline's own figure,
    against the run's cloud, is cd_um_trajectory); the reference and the crop radius."""
    own = scn.evaluation.reference == "trajectory"
    crop = crop_radius if crop_radius > 0 else "auto"        # "auto" explains an empty overlap
    cd = res.chamfer if own else chamfer_distance(res.registered, reference.points, crop,
                                                   axis_xy=fovea[:2])
    return {"cd_um": cd * 1e6, "cd_um_trajectory": res.chamfer * 1e6,
            "evaluation_reference": scn.evaluation.reference,
            "n_reference_points": int(len(reference.points)),
            "crop_radius_mm": crop_radius * 1e3}


def _figures(scn, res, oct_cloud, target, acquirer, acquisition_s, sim_s) -> dict:
    truth = acquirer.scene(scn).truth
    fid_oct = to_zup(oct_cloud.cscan.truth.world_to_image(truth.fiducials))
    tre = true_fiducial_tre(res, fid_oct, truth.fiducials)
    return {
        "scenario": scn.model_dump(mode="json"),
        "radius_iioct_mm": res.sphere_target.radius * 1e3,
        "radius_oct_before_cc_mm": res.sphere_source.radius * 1e3,
        "radius_oct_after_cc_mm": res.sphere_corrected.radius * 1e3,
        "radius_true_mm": truth.radius * 1e3,
        "mfme_um": res.mfme * 1e6,
        "tre_um": float(tre.mean() * 1e6),
        "n_iioct_points": int(len(target.points)),
        "n_iioct_dropouts": int((~target.valid).sum()),
        "n_oct_points": int(len(oct_cloud.points)),
        "acquisition_time_s": acquisition_s,
        "method": res.config.method,
        "icp": _icp_figures(res),
        "cpd": _cpd_figures(res),
        "timings_s": {"simulation": sim_s, **res.timings_s},
        "versions": versions(),
    }


def _icp_figures(res: PipelineResult) -> dict:
    """ICP outcome; for a CPD run only its status."""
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


def _record(rec, acquirer, scn, oct_cloud, target, reference, out: RunOutput) -> None:
    """Scene, tip path, clouds per stage, fiducials, distance colouring, a B-scan, figures."""
    if not rec.enabled:
        return
    res, distances, fig = out.result, out.distances, out.figures
    scene = acquirer.scene(scn)
    mesh = retina_mesh(scene.eye)
    T = scene.T_world_eye
    rec.mesh("/eye/retina", np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3], mesh.faces)
    rec.path("/robot/tip_path", target.scan.motion.positions)
    rec.points("/clouds/iioct", target.points, color=(80, 200, 255))
    if reference is not target:
        rec.points("/clouds/iioct_reference", reference.points, color=(150, 150, 255),
                   radius=10e-6)
    for stage in ("raw", "corrected", "aligned", "registered"):
        rec.points(f"/clouds/oct_{stage}", getattr(res, stage), color=(255, 180, 60))
    rec.points("/clouds/oct_by_distance", res.registered, values=distances)
    rec.points("/fiducials/true", scene.truth.fiducials, color=(255, 60, 200), radius=60e-6)
    rec.points("/fiducials/registered", res.fiducials_registered, color=(60, 255, 120),
               radius=60e-6)
    volume = oct_cloud.cscan.volume
    rec.image("/oct/bscan", volume[:, :, volume.shape[2] // 2].T)
    for key in ("cd_um", "mfme_um", "radius_oct_after_cc_mm"):
        rec.scalar(f"/metrics/{key}", fig[key])
    rec.text("/summary", f"# {scn.name}\nCC: {scn.pipeline.curvature_correction}; "
                         f"CD {fig['cd_um']:.1f} µm; MFME {fig['mfme_um']:.1f} µm "
                         f"(against the {fig['evaluation_reference']} reference)")
