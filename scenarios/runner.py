"""One registration run: scenario -> simulated acquisitions -> annotations -> octreg.register
-> figures (paper-style and, from the simulator's truth, exact).

The pipeline gets what a rig would have: the segmented OCT surface, the iiOCT cloud from
measured tip poses and M-scan distances, and landmarks and fiducials picked in each cloud by a
simulated annotator (the cloud point nearest to the true point plus Gaussian annotation noise,
as seed 000 picks them among measured points). Truth enters only ``_evaluate``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from octreg import (CPDConfig, ICPConfig, Landmarks, PipelineResult, RegistrationConfig,
                    SurfaceCloud, fit_sphere, nearest_distances, overlap_radius, register, to_zup)

from sim.eye_model import retina_mesh

from .acquire import Acquirer, IioctCloud, OctCloud, streams
from .evaluation import true_fiducial_tre
from .io import versions
from .record import NullRecorder
from .schema import Scenario

LEFT_BEHIND = 100e-6     # [m] a registered OCT point this far from every iiOCT point


@dataclass(frozen=True)
class RunOutput:
    """figures: the result.json content; distances: (N,) nearest iiOCT distance [m] of every
    registered OCT point, in the source's order (paired across CC off/on); in_crop: (N,) those
    inside the Chamfer crop (Fig. 7)."""

    figures: dict
    distances: np.ndarray
    in_crop: np.ndarray
    result: PipelineResult
    target_points: np.ndarray


def run(scn: Scenario, acquirer: Acquirer | None = None, recorder=None) -> RunOutput:
    """Simulate and register one scenario."""
    acquirer = acquirer or Acquirer()
    recorder = recorder or NullRecorder()
    t0 = time.perf_counter()
    oct_cloud = acquirer.oct(scn)
    target_cloud, acquisition_s = acquirer.iioct(scn)
    sim_s = time.perf_counter() - t0
    rngs = streams(scn.seed)
    source, target = _annotate(scn, oct_cloud, target_cloud, acquirer, rngs)
    res = register(source, target, pipeline_config(scn))
    distances, in_crop = _distances(res, target)
    figures = _figures(scn, res, oct_cloud, target_cloud, acquirer, acquisition_s, sim_s)
    figures |= _shape_figures(res, distances, in_crop)
    _record(recorder, acquirer, scn, oct_cloud, target_cloud, res, distances)
    return RunOutput(figures, distances, in_crop, res, target.points)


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


def _annotate(scn, oct_cloud: OctCloud, target: IioctCloud, acquirer, rngs):
    """Landmarks and fiducials picked in each cloud by the simulated annotator."""
    truth = acquirer.scene(scn).truth
    sigma = scn.oct.annotation_noise_um * 1e-6
    world = np.vstack([truth.fovea, truth.onh, truth.fiducials])
    in_oct = to_zup(oct_cloud.cscan.truth.world_to_image(world))
    picks_oct = _pick(oct_cloud.points, in_oct, sigma, rngs["annotate_oct"])
    picks_iioct = _pick(target.points, world, sigma, rngs["annotate_iioct"])
    return (SurfaceCloud(oct_cloud.points, Landmarks(*picks_oct[:2]), picks_oct[2:]),
            SurfaceCloud(target.points, Landmarks(*picks_iioct[:2]), picks_iioct[2:]))


def _pick(cloud: np.ndarray, true_points: np.ndarray, sigma: float, rng) -> np.ndarray:
    """The cloud points nearest to true points displaced by N(0, sigma) (K, 3)."""
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return cloud[cKDTree(cloud).query(aimed)[1]]


def _distances(res: PipelineResult, target: SurfaceCloud) -> tuple[np.ndarray, np.ndarray]:
    """Nearest iiOCT distance (N,) of every registered OCT point, and whether it lies inside
    the Chamfer crop (the z-parallel cylinder through the iiOCT fovea)."""
    axis = target.landmarks.fovea[:2]
    radius = overlap_radius(res.registered, target.points, axis)
    in_crop = np.linalg.norm(res.registered[:, :2] - axis, axis=1) <= radius
    return nearest_distances(res.registered, target.points), in_crop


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
        "cd_um": res.chamfer * 1e6,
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


def _record(rec, acquirer, scn, oct_cloud, target, res, distances) -> None:
    """Scene, tip path, clouds per stage, fiducials, distance colouring, a B-scan, figures."""
    if not rec.enabled:
        return
    scene = acquirer.scene(scn)
    mesh = retina_mesh(scene.eye)
    T = scene.T_world_eye
    rec.mesh("/eye/retina", np.asarray(mesh.vertices) @ T[:3, :3].T + T[:3, 3], mesh.faces)
    rec.path("/robot/tip_path", target.scan.motion.positions)
    rec.points("/clouds/iioct", target.points, color=(80, 200, 255))
    for stage in ("raw", "corrected", "aligned", "registered"):
        rec.points(f"/clouds/oct_{stage}", getattr(res, stage), color=(255, 180, 60))
    rec.points("/clouds/oct_by_distance", res.registered, values=distances)
    rec.points("/fiducials/true", scene.truth.fiducials, color=(255, 60, 200), radius=60e-6)
    rec.points("/fiducials/registered", res.fiducials_registered, color=(60, 255, 120),
               radius=60e-6)
    volume = oct_cloud.cscan.volume
    rec.image("/oct/bscan", volume[:, :, volume.shape[2] // 2].T)
    for key, value in (("cd_um", res.chamfer * 1e6), ("mfme_um", res.mfme * 1e6),
                       ("radius_after_cc_mm", res.sphere_corrected.radius * 1e3)):
        rec.scalar(f"/metrics/{key}", value)
    rec.text("/summary", f"# {scn.name}\nCC: {scn.pipeline.curvature_correction}; "
                         f"CD {res.chamfer * 1e6:.1f} µm; MFME {res.mfme * 1e6:.1f} µm")
