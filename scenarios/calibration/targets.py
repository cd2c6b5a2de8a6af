"""Targets of a calibration run, picked in a volume as the user of seed 001 picks them (III-C,
III-D): on the board, voxels "slightly above the holes"; in the retina, voxels in the
subretinal space at arbitrary U and W. The user looks at the image, so the picks are image
positions (oct frame, on voxels) and only those go to the pipeline. Each target's physical
position, where the picked voxel really is (through the fan and, below the ILM, through the
refraction), is kept beside it for the evaluation. Like the annotator, the simulated user
reads the truth of what the image shows (the displayed holes, ILM and RPE) to pick them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.calibration.render import CalibCScan
from sim.calibration.scene import CalibScene
from sim.calibration.truth import board_truth

from ..errors import ConfigurationError
from .specs import TargetSpec


@dataclass(frozen=True)
class Targets:
    """image: (K, 3) picked voxels, oct frame [m] (what the pipeline gets); world: (K, 3)
    where those voxels image in the scene [m] (evaluation only); below_surface: (K,) bool,
    picked under the ILM."""

    image: np.ndarray
    world: np.ndarray
    below_surface: np.ndarray


def pick_targets(scene: CalibScene, cscan: CalibCScan, spec: TargetSpec,
                 rng: np.random.Generator) -> Targets:
    """``spec.n_targets`` targets in the planning volume ``cscan`` (needle retracted)."""
    if scene.target == "board":
        return _board(scene, cscan, spec, rng)
    return _retina(scene, cscan, spec, rng)


def _board(scene, cscan, spec: TargetSpec, rng) -> Targets:
    """Displayed hole centres at least ``margin`` inside the field, ``above_hole``
    above the board in the image, rounded to voxels; holes drawn without replacement."""
    shown = board_truth(scene, cscan).displayed
    size = cscan.voxel_size
    extent = np.array(cscan.volume.shape) * size
    m = spec.margin
    inside = np.flatnonzero(np.all((shown[:, [0, 2]] >= m)
                                   & (shown[:, [0, 2]] <= extent[[0, 2]] - m), axis=1))
    if len(inside) < spec.n_targets:
        raise ConfigurationError(f"target.n_targets: expected at most {len(inside)} board holes "
                                 f"{spec.margin * 1e6:g} µm inside the field, got "
                                 f"{spec.n_targets}")
    picked = shown[rng.choice(inside, spec.n_targets, replace=False)]
    picked[:, 1] -= spec.above_hole
    image = np.rint(picked / size) * size
    return Targets(image, cscan.truth.image_to_world(image), np.zeros(len(image), bool))


def _retina(scene, cscan, spec: TargetSpec, rng) -> Targets:
    """Uniform U, W at least ``margin`` inside the field; V at ``subretinal_fraction`` of
    the way from the ILM to the RPE as they are displayed there, rounded to voxels."""
    size = cscan.voxel_size
    U, _, W = cscan.volume.shape
    m, k = spec.margin, spec.n_targets
    u = np.rint(rng.uniform(m / size[0], U - 1 - m / size[0], k)).astype(int)
    w = np.rint(rng.uniform(m / size[2], W - 1 - m / size[2], k)).astype(int)
    ilm, rpe = cscan.truth.surface_v[u, w], cscan.tissue.surface_v[u, w]
    v = np.rint(ilm + spec.subretinal_fraction * (rpe - ilm))
    image = np.column_stack([u, v, w]) * size
    return Targets(image, cscan.tissue.image_to_world(image), np.ones(k, bool))
