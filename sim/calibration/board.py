"""The aluminium target board of seed 001 (III-A): a plate with a square grid of through holes,
generated in memory as a closed trimesh (nothing read from or written to disk). Numbers and
their sources: assets/fixtures/target_board/README.md.

Board frame: origin at the centre of the top surface, +z its outward normal (toward the OCT),
holes on the grid (i - (n - 1) / 2) * pitch along x and y. The plate is exactly n pitches
wide, so each hole sits in a pitch x pitch cell: the top surface is tiled by one annulus per
cell (a circle of ``segments`` vertices joined to the cell's square border at the same angles),
the bottom mirrors it, and walls close the holes and the outer border.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh

from ..errors import ConfigurationError

HOLE_RADIUS = 117e-6          # [m] seed 001, III-A: "hole radius of around 117 um"
HOLE_PITCH = 605e-6           # [m] seed 001, III-A: "around 605 um" between hole centres


@dataclass(frozen=True)
class TargetBoardSpec:
    """hole_radius, pitch, thickness [m]; holes (nx, ny) per row and column; segments per
    hole circle (a multiple of 8, so neighbouring cells share their border vertices)."""

    hole_radius: float = HOLE_RADIUS
    pitch: float = HOLE_PITCH
    holes: tuple[int, int] = (9, 9)
    thickness: float = 0.5e-3
    segments: int = 64

    def __post_init__(self):
        half = 0.5 * self.pitch
        checks = (("hole_radius", 0 < self.hole_radius < half, f"in (0, pitch / 2 = {half}) m"),
                  ("thickness", self.thickness > 0, "> 0 m"),
                  ("holes", len(self.holes) == 2 and min(self.holes) >= 1,
                   "(nx >= 1, ny >= 1)"),
                  ("segments", self.segments >= 8 and self.segments % 8 == 0,
                   "a multiple of 8"))
        for name, ok, expected in checks:
            if not ok:
                raise ConfigurationError(f"{name}: expected {expected}, got "
                                         f"{getattr(self, name)!r}")

    @property
    def size(self) -> np.ndarray:
        """(2,) plate extent along x and y [m]."""
        return np.asarray(self.holes, dtype=float) * self.pitch


def hole_centres(spec: TargetBoardSpec) -> np.ndarray:
    """(nx * ny, 3) hole centres on the top surface, board frame [m], x fastest."""
    gx, gy = [(np.arange(n) - 0.5 * (n - 1)) * spec.pitch for n in spec.holes]
    x, y = np.meshgrid(gx, gy, indexing="xy")
    return np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])


def board_mesh(spec: TargetBoardSpec) -> trimesh.Trimesh:
    """The closed plate mesh (board frame, top at z = 0, bottom at -thickness), outward
    normals."""
    ring, border = _cell_rings(spec)
    S = spec.segments
    centres = hole_centres(spec)[:, :2]
    top = np.concatenate([np.vstack([ring + c, border + c]) for c in centres])
    verts = np.vstack([np.column_stack([top, np.zeros(len(top))]),
                       np.column_stack([top, np.full(len(top), -spec.thickness)])])
    k = np.arange(S)
    quads = []
    for cell in range(len(centres)):
        a = cell * 2 * S
        i, j = a + k, a + (k + 1) % S                        # circle vertices
        quads.append(np.column_stack([i, i + S, j + S, j]))  # top annulus
    annulus = np.vstack(quads)
    n_top = len(top)
    wall = np.column_stack([annulus[:, 0], annulus[:, 3],
                            annulus[:, 3] + n_top, annulus[:, 0] + n_top])
    faces = _triangles(np.vstack([annulus, annulus + n_top, wall]))
    mesh = trimesh.Trimesh(verts, faces, process=False)
    mesh.merge_vertices(digits_vertex=12)
    mesh = _close_border(mesh, spec)
    return _oriented(mesh, spec)


def _cell_rings(spec: TargetBoardSpec) -> tuple[np.ndarray, np.ndarray]:
    """(segments, 2) hole circle and the cell's square border at the same angles [m]."""
    phi = 2 * np.pi * np.arange(spec.segments) / spec.segments
    u = np.column_stack([np.cos(phi), np.sin(phi)])
    u[np.abs(u) < 1e-15] = 0.0
    square = 0.5 * spec.pitch * u / np.abs(u).max(axis=1, keepdims=True)
    return spec.hole_radius * u, square


def _triangles(quads: np.ndarray) -> np.ndarray:
    return np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


def _close_border(mesh: trimesh.Trimesh, spec: TargetBoardSpec) -> trimesh.Trimesh:
    """Add the outer side walls: one quad per open edge of the top surface's outer border."""
    edges = mesh.edges_sorted
    unique, count = np.unique(edges, axis=0, return_counts=True)
    open_edges = unique[count == 1]
    v = mesh.vertices
    half = 0.5 * spec.size
    on_border = (np.isclose(np.abs(v[:, 0]), half[0], atol=1e-12)
                 | np.isclose(np.abs(v[:, 1]), half[1], atol=1e-12))
    top_edges = open_edges[on_border[open_edges].all(axis=1) & (v[open_edges[:, 0], 2] == 0)
                           & (v[open_edges[:, 1], 2] == 0)]
    below = _vertex_below(v, -spec.thickness)
    walls = np.column_stack([top_edges[:, 0], top_edges[:, 1],
                             below[top_edges[:, 1]], below[top_edges[:, 0]]])
    return trimesh.Trimesh(v, np.vstack([mesh.faces, _triangles(walls)]), process=False)


def _vertex_below(v: np.ndarray, z: float) -> np.ndarray:
    """(V,) index of the vertex at (x, y, z) below each vertex (-1: none)."""
    key = {(round(x, 12), round(y, 12)): i for i, (x, y, zz) in enumerate(v) if zz == z}
    return np.array([key.get((round(x, 12), round(y, 12)), -1) for x, y, _ in v])


def _oriented(mesh: trimesh.Trimesh, spec: TargetBoardSpec) -> trimesh.Trimesh:
    """Flip faces whose normal points into the plate: top +z, bottom -z, hole walls toward the
    hole axis, border walls away from the plate centre."""
    tri = mesh.triangles
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    c = tri.mean(axis=1)
    want = np.zeros_like(n)
    flat = np.abs(n[:, 2]) > 0.5 * np.linalg.norm(n, axis=1)
    want[flat, 2] = np.where(c[flat, 2] > -0.5 * spec.thickness, 1.0, -1.0)
    centres = hole_centres(spec)[:, :2]
    nearest = centres[np.argmin(((c[:, None, :2] - centres[None]) ** 2).sum(-1), axis=1)]
    mid = 0.5 * (spec.hole_radius + 0.5 * spec.pitch)          # between rim and cell border
    inner = np.linalg.norm(c[:, :2] - nearest, axis=1) < mid
    want[~flat & inner, :2] = nearest[~flat & inner] - c[~flat & inner, :2]
    want[~flat & ~inner, :2] = c[~flat & ~inner, :2]
    faces = mesh.faces.copy()
    flip = np.einsum("ij,ij->i", n, want) < 0
    faces[flip] = faces[flip][:, ::-1]
    return trimesh.Trimesh(mesh.vertices, faces, process=False)
