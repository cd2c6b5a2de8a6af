"""The simulated annotator of seed 000: it picks the fovea, the ONH and the fiducials among the
measured points of each cloud, aiming at the true point with Gaussian error (truth plus its
error model: the one place outside the evaluation where the simulator's truth is read, as a
human annotator sees the real eye)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from octreg import Landmarks, SurfaceCloud, to_zup

from .acquire import IioctCloud, OctCloud
from .specs import AnnotatorSpec


def annotate(spec: AnnotatorSpec, truth, oct_cloud: OctCloud, target: IioctCloud,
             reference: IioctCloud, rngs: dict) -> tuple[SurfaceCloud, SurfaceCloud]:
    """(source, target) clouds with their annotations. In the OCT cloud: landmarks and
    fiducials; on the iiOCT side the landmarks in the run's cloud (they drive the
    registration) and the fiducials in the evaluation reference (they only evaluate it).
    ``truth``: the scene's ``EyeTruth`` (world frame)."""
    world = np.vstack([truth.fovea, truth.onh, truth.fiducials])
    in_oct = to_zup(oct_cloud.cscan.truth.world_to_image(world))
    picks_oct = pick(oct_cloud.points, in_oct, spec.sigma, rngs["annotate_oct"])
    landmarks = pick(target.points, world[:2], spec.sigma, rngs["annotate_iioct"])
    fiducials = pick(reference.points, world[2:], spec.sigma, rngs["annotate_iioct"])
    return (SurfaceCloud(oct_cloud.points, Landmarks(*picks_oct[:2]), picks_oct[2:]),
            SurfaceCloud(target.points, Landmarks(*landmarks), fiducials))


def pick(cloud: np.ndarray, true_points: np.ndarray, sigma: float,
         rng: np.random.Generator) -> np.ndarray:
    """The cloud (N, 3) points nearest to true points (K, 3) [m] displaced by N(0, sigma)."""
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return cloud[cKDTree(cloud).query(aimed)[1]]
