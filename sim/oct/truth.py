"""Ground truth of a C-scan, for evaluation only: the exact A-scan geometry, the surface hits,
the pose of the oct image frame, and the maps between image and world along the A-scans.

Image points are in the oct frame in metres, (u du, v dv, w dw) as ``octreg.cscan_surface``
returns them, with continuous (u, w, v). Between A-scans the last beam segment (origin,
direction, OPL at the origin) is interpolated bilinearly; at the A-scans themselves the maps
are exact. They hold beyond the last refracting surface (the vitreous and the retina).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.spatial import cKDTree

from ..errors import OctError

_FD_STEP = 1e-4          # [A-scan indices] finite difference of the Newton Jacobian
_TOL = 1e-9              # [m] lateral miss distance accepted by world_to_image


@dataclass(frozen=True, eq=False)
class OctTruth:
    """Exact values of one C-scan (never shown to the pipeline).

    T_world_oct, T_world_scanner: (4, 4). voxel_size: (3,) [m]. zero_delay: OPL at v = 0 [m];
    pixel_opl: OPL per depth pixel [m]. origin, direction: (U, W, 3) last beam segment in the
    world (NaN: stopped in the optics); opl0: (U, W) OPL at origin [m]; n_last: its index;
    dist: (U, W) distance to the first surface [m] (NaN: none); geom: (U, W) MuJoCo geom id of
    that surface (-1: none).
    """

    T_world_oct: np.ndarray
    T_world_scanner: np.ndarray
    voxel_size: np.ndarray
    zero_delay: float
    pixel_opl: float
    origin: np.ndarray
    direction: np.ndarray
    opl0: np.ndarray
    n_last: float
    dist: np.ndarray
    geom: np.ndarray

    @property
    def hits_world(self) -> np.ndarray:
        """(U, W, 3) exact first-surface points [m] (NaN: none)."""
        return self.origin + self.dist[..., None] * self.direction

    @property
    def surface_v(self) -> np.ndarray:
        """(U, W) continuous depth pixel of the first surface (NaN: none)."""
        return (self.opl0 + self.n_last * self.dist - self.zero_delay) / self.pixel_opl

    def surface_oct(self) -> np.ndarray:
        """(U, W, 3) exact first surface in the oct frame [m], continuous depth (NaN: none)."""
        u, w = np.meshgrid(np.arange(self.dist.shape[0]), np.arange(self.dist.shape[1]),
                           indexing="ij")
        return np.stack([u, self.surface_v, w], axis=-1) * self.voxel_size

    def image_to_world(self, points_oct: np.ndarray) -> np.ndarray:
        """World points (N, 3) [m] of oct-frame points (N, 3) [m], along their A-scans."""
        p = _points(points_oct, "points_oct")
        fu, fv, fw = (p / self.voxel_size).T
        o, d, opl0 = self._beam(fu, fw)
        s = (self.zero_delay + fv * self.pixel_opl - opl0) / self.n_last
        return o + s[:, None] * d

    def world_to_image(self, points_world: np.ndarray, iterations: int = 30) -> np.ndarray:
        """oct-frame points (N, 3) [m] where world points (N, 3) [m] are displayed; NaN for
        points no A-scan passes within 1 nm of (outside the scanned field). Remembered per
        input (the runs of a sweep ask for the same landmarks again)."""
        p = _points(points_world, "points_world")
        key = (p.tobytes(), p.shape, iterations)
        if key not in self._inverted:
            self._inverted[key] = self._world_to_image(p, iterations)
            self._inverted[key].setflags(write=False)
        return self._inverted[key].copy()

    @cached_property
    def _inverted(self) -> dict:
        return {}

    def _world_to_image(self, p: np.ndarray, iterations: int) -> np.ndarray:
        fu, fw = self._initial_guess(p)
        R = self.T_world_scanner[:3, :3]
        for _ in range(iterations):
            r = self._miss(p, fu, fw, R)
            J = np.stack([(self._miss(p, fu + _FD_STEP, fw, R) - r) / _FD_STEP,
                          (self._miss(p, fu, fw + _FD_STEP, R) - r) / _FD_STEP], axis=-1)
            step = np.linalg.solve(J, -r[..., None])[..., 0]
            fu = np.clip(fu + step[:, 0], 0.0, self.dist.shape[0] - 1.0)
            fw = np.clip(fw + step[:, 1], 0.0, self.dist.shape[1] - 1.0)
        o, d, opl0 = self._beam(fu, fw)
        q = p - o
        along = np.einsum("ij,ij->i", q, d)
        fv = (opl0 + self.n_last * along - self.zero_delay) / self.pixel_opl
        out = np.column_stack([fu, fv, fw]) * self.voxel_size
        out[np.linalg.norm(q - along[:, None] * d, axis=1) > _TOL] = np.nan
        return out

    def _beam(self, fu, fw):
        """Bilinearly interpolated (origin, unit direction, opl0) at fractional indices."""
        o = _bilinear(self.origin, fu, fw)
        d = _bilinear(self.direction, fu, fw)
        return o, d / np.linalg.norm(d, axis=1, keepdims=True), _bilinear(self.opl0, fu, fw)

    def _miss(self, p, fu, fw, R):
        """(N, 2) offset of p from the beam at (fu, fw), along the scanner's x and y axes."""
        o, d, _ = self._beam(fu, fw)
        q = p - o
        e = q - np.einsum("ij,ij->i", q, d)[:, None] * d
        return e @ R[:, :2]

    def _initial_guess(self, p):
        ok, tree = self._hit_tree
        _, k = tree.query(p)
        u, w = np.divmod(ok[k], self.dist.shape[1])
        return u.astype(float), w.astype(float)

    @cached_property
    def _hit_tree(self) -> tuple[np.ndarray, cKDTree]:
        """(flat indices of the A-scans with a hit, a tree over their hits), built once."""
        hits = self.hits_world.reshape(-1, 3)
        ok = np.flatnonzero(np.isfinite(hits[:, 0]))
        if not len(ok):
            raise OctError("world_to_image: expected a C-scan with surface hits, got none")
        return ok, cKDTree(hits[ok])


def _bilinear(grid: np.ndarray, fu: np.ndarray, fw: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a (U, W, ...) grid at fractional indices (N,)."""
    U, W = grid.shape[:2]
    i = np.clip(np.floor(fu).astype(int), 0, U - 2)
    j = np.clip(np.floor(fw).astype(int), 0, W - 2)
    a, b = fu - i, fw - j
    shape = (-1,) + (1,) * (grid.ndim - 2)
    a, b = a.reshape(shape), b.reshape(shape)
    out = 0.0
    for weight, value in (((1 - a) * (1 - b), grid[i, j]), (a * (1 - b), grid[i + 1, j]),
                          ((1 - a) * b, grid[i, j + 1]), (a * b, grid[i + 1, j + 1])):
        out = out + np.where(weight == 0, 0.0, weight * value)     # a stopped neighbour
    return out                                                      # with weight 0 is fine


def _points(points, name: str) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise OctError(f"{name}: expected an (N, 3) array [m], got shape {p.shape}")
    return p
