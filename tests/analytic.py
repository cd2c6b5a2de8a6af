"""Analytic clouds built by the tests: spherical caps, pits, rigid motions."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def grid_xy(half: float, n: int) -> np.ndarray:
    """(n*n, 2) square grid over [-half, half]^2 [m]."""
    g = np.linspace(-half, half, n)
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def cap(radius: float, xy: np.ndarray, center=(0.0, 0.0, 0.0), depth=None) -> np.ndarray:
    """Lower spherical cap (bowl opening +z) over xy offsets from the centre; ``depth(xy)`` (N,)
    pushes points radially outward (a pit) [m]."""
    c = np.asarray(center, dtype=float)
    z = -np.sqrt(radius ** 2 - np.sum(xy ** 2, axis=1))
    p = np.column_stack([xy, z])
    if depth is not None:
        p += depth(xy)[:, None] * p / radius
    return p + c


def gaussian_pit(depth: float, sigma: float, at=(0.0, 0.0)):
    """depth(xy) of a Gaussian pit [m]."""
    at = np.asarray(at)
    return lambda xy: depth * np.exp(-np.sum((xy - at) ** 2, axis=1) / (2 * sigma ** 2))


def rigid(rotvec, t) -> np.ndarray:
    """4x4 transform from a rotation vector [rad] and a translation [m]."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def apply(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return np.asarray(p) @ T[:3, :3].T + T[:3, 3]


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle of R_a R_b^T [deg]."""
    return float(np.rad2deg(Rotation.from_matrix(R_a @ R_b.T).magnitude()))


def serpentine(side, spacing, center):
    """Corners (N, 3) [m] of a square serpentine grid (rows along x) in the plane z = center[2]."""
    ys = np.arange(0.0, side + 1e-12, spacing) - side / 2
    xs = np.array([-side / 2, side / 2])
    rows = [np.column_stack([xs if i % 2 == 0 else xs[::-1], [y, y], [0.0, 0.0]])
            for i, y in enumerate(ys)]
    return np.vstack(rows) + np.asarray(center, dtype=float)


def cpd_bowls(nodes: int = 20, targets: int = 90, seed: int = 3):
    """(centroids, target) for CPD's E-step tests, centred on the target's mean [m]: a flat
    bowl of nodes x nodes points (the flattened OCT before CC, radius 20.6 mm) 100 µm off a
    noisy steep bowl of targets x targets points (the 9.356 mm iiOCT sphere) over 8 x 8 mm."""
    rng = np.random.default_rng(seed)
    tgt = cap(9.356e-3, grid_xy(4e-3, targets), center=(0.0, 0.0, 9.356e-3))
    tgt = tgt + rng.normal(scale=10e-6, size=tgt.shape)
    src = cap(20.6e-3, grid_xy(3.96e-3, nodes), center=(0.0, 0.0, 20.6e-3)) + [1e-4, 0, 0]
    origin = tgt.mean(axis=0)
    return src - origin, tgt - origin
