"""The T1 S1-sized ICP pair of the benchmark: 65 536 OCT points (the corrected OCT surface, 2.8 µm
axial quantisation) against 40 000 iiOCT points with 10 µm noise, the source 200 µm and 2° off."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sim.eye import model_eye


def _grid(half: float, n: int) -> np.ndarray:
    g = np.linspace(-half, half, n)
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def make_icp_pair(rng: np.random.Generator, offset: float = 200e-6, angle_deg: float = 2.0):
    """(src, tgt, T_true, fid_src, fid_tgt): T_true maps src onto tgt, fiducials exact."""
    eye = model_eye()
    tgt = eye.surface(_grid(5e-3, 200))
    tgt += rng.normal(scale=10e-6, size=(len(tgt), 1)) * tgt / np.linalg.norm(tgt, axis=1,
                                                                              keepdims=True)
    src_true = eye.surface(_grid(4.9e-3, 256) + 11e-6)
    src_true[:, 2] = np.round(src_true[:, 2] / 2.8e-6) * 2.8e-6
    axis = rng.normal(size=3)
    direction = rng.normal(size=3)
    fovea = np.array([0.0, 0.0, -eye.radius])
    R = Rotation.from_rotvec(np.deg2rad(angle_deg) * axis / np.linalg.norm(axis)).as_matrix()
    T_true = np.eye(4)
    T_true[:3, :3] = R
    T_true[:3, 3] = fovea - R @ fovea + offset * direction / np.linalg.norm(direction)
    T_inv = np.linalg.inv(T_true)
    src = src_true @ T_inv[:3, :3].T + T_inv[:3, 3]
    fid_tgt = eye.surface(np.asarray(eye.fiducials_xy))
    fid_src = fid_tgt @ T_inv[:3, :3].T + T_inv[:3, 3]
    return src, tgt, T_true, fid_src, fid_tgt
