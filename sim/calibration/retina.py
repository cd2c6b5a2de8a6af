"""The open-sky retina of seed 001 (II-E, Fig. 1b): a patch of porcine retina under the OCT, air
above, tissue of index n = 1.33 below its top surface (the ILM), the RPE about 250 um deeper.

Patch frame: origin at the ILM's lowest point, +z toward the OCT. The ILM is flat (default) or
the inside of an eye cup of radius ``radius`` (centre at +radius on z); the RPE is the parallel
surface ``RPE_DEPTH`` below it. Both are meshes built in memory; the OCT refracts at the ILM
(Snell) and its volume draws the retinal layers of ``sim.oct.volume`` below the ILM, where the
RPE band starts at the same ``RPE_DEPTH``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigurationError
from ..eye_model import grid_mesh
from ..oct.volume import TISSUE_LAYERS

N_TISSUE = 1.33                     # seed 001, II-E: retina index, refs [28], [29]
RPE_DEPTH = TISSUE_LAYERS[-1][0]    # [m] top of the RPE band below the ILM (242 um)
_GRID_SHIFT = np.array([0.3819660112501051, 0.6180339887498949])   # off the scan grid


@dataclass(frozen=True)
class RetinaPatchSpec:
    """n_tissue: refractive (and group) index below the ILM; radius [m] of the eye cup (inf:
    flat); half_extent [m] of the square patch; spacing [m] of its mesh grid."""

    n_tissue: float = N_TISSUE
    radius: float = np.inf
    half_extent: float = 2.5e-3
    spacing: float = 50e-6

    def __post_init__(self):
        checks = (("n_tissue", self.n_tissue >= 1.0, "a refractive index >= 1"),
                  ("radius", self.radius > 2 * self.half_extent,
                   f"> 2 half_extent = {2 * self.half_extent} m (or inf for a flat patch)"),
                  ("spacing", 0 < self.spacing < self.half_extent, "in (0, half_extent) m"))
        for name, ok, expected in checks:
            if not ok:
                raise ConfigurationError(f"{name}: expected {expected}, got "
                                         f"{getattr(self, name)!r}")

    def height(self, xy: np.ndarray, depth: float = 0.0) -> np.ndarray:
        """(N,) z [m] of the surface ``depth`` [m] below the ILM (0: the ILM) at patch-frame
        lateral positions xy (N, 2)."""
        rho2 = np.sum(np.asarray(xy, dtype=float) ** 2, axis=-1)
        if np.isinf(self.radius):
            return np.full(rho2.shape, -depth)
        R = self.radius
        return R - np.sqrt((R + depth) ** 2 - rho2)

    def normal(self, xy: np.ndarray) -> np.ndarray:
        """(N, 3) unit ILM normals (toward the OCT) at lateral positions xy (N, 2)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        if np.isinf(self.radius):
            return np.tile([0.0, 0.0, 1.0], (len(xy), 1))
        p = np.column_stack([xy, self.height(xy)])
        n = np.array([0.0, 0.0, self.radius]) - p
        return n / np.linalg.norm(n, axis=1, keepdims=True)


def patch_mesh(spec: RetinaPatchSpec, depth: float = 0.0) -> trimesh.Trimesh:
    """The surface ``depth`` [m] below the ILM (0: ILM, RPE_DEPTH: RPE), patch frame."""
    n = int(round(2 * spec.half_extent / spec.spacing)) + 1
    g = np.linspace(-spec.half_extent, spec.half_extent, n)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    xy = xy + _GRID_SHIFT * spec.spacing          # keep mesh vertices and edges off the beams
    return grid_mesh(np.column_stack([xy, spec.height(xy, depth)]), n)
