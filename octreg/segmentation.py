"""Surface extraction: the first bright pixel along every A-scan (seed 000, feature extraction).

C-scan volumes are (U, V, W) arrays — U lateral fast axis, V depth (increasing away from the
scanner), W slow axis, origin at the volume corner — the ``oct`` image frame. Surface points
are returned in that frame in metres, (u du, v dv, w dw). ``R_ZUP_OCT`` turns them into a
right-handed frame whose +z points back toward the scanner (x = U, y = W, z = -V), in which the
retina is a bowl opening toward +z as the registration expects.

M-scans are (T, D) arrays: T consecutive A-scans of D depth pixels.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidCloudError
from .validation import as_positive, as_real, as_voxel_size

# rows: x, y, z of the z-up frame in terms of (U, V, W)
R_ZUP_OCT = np.array([[1.0, 0.0, 0.0],
                      [0.0, 0.0, 1.0],
                      [0.0, -1.0, 0.0]])


def first_bright_index(ascans: np.ndarray, threshold: float, axis: int = -1) -> np.ndarray:
    """Index of the first sample >= threshold along ``axis``; -1 where there is none."""
    bright = np.asarray(ascans) >= threshold
    idx = np.argmax(bright, axis=axis)
    return np.where(bright.any(axis=axis), idx, -1)


def cscan_surface(volume: np.ndarray, voxel_size, threshold: float) -> np.ndarray:
    """Surface points (K, 3) [m] in the oct frame, one per A-scan that crosses ``threshold``.

    volume: (U, V, W) intensities; voxel_size: (du, dv, dw) [m]. A-scans without a bright pixel
    give no point.
    """
    vol = np.asarray(volume)
    if vol.ndim != 3 or min(vol.shape) == 0:
        raise InvalidCloudError(f"cscan_surface: expected a (U, V, W) volume, "
                                f"got shape {vol.shape}")
    size = as_voxel_size(voxel_size)
    threshold = as_real(threshold, "threshold", "a finite intensity")
    v = first_bright_index(vol, threshold, axis=1)          # (U, W)
    u_idx, w_idx = np.nonzero(v >= 0)
    return np.column_stack([u_idx, v[u_idx, w_idx], w_idx]) * size


def mscan_distances(mscan: np.ndarray, pixel_size: float, threshold: float,
                    offset: float = 0.0) -> np.ndarray:
    """Distances (T,) [m] from the probe tip to the surface for each A-scan of a (T, D) M-scan.

    distance = offset + index * pixel_size; NaN where an A-scan has no bright pixel (dropout).
    """
    m = np.asarray(mscan)
    if m.ndim != 2 or min(m.shape) == 0:
        raise InvalidCloudError(f"mscan_distances: expected a (T, D) M-scan, got shape {m.shape}")
    pixel_size = as_positive(pixel_size, "pixel_size", "a finite pixel size > 0 [m]")
    threshold = as_real(threshold, "threshold", "a finite intensity")
    offset = as_real(offset, "offset", "a finite distance [m]")
    idx = first_bright_index(m, threshold, axis=1)
    return np.where(idx >= 0, offset + idx * pixel_size, np.nan)


def to_zup(points_oct: np.ndarray) -> np.ndarray:
    """oct-frame points (N, 3) [m] -> the z-up registration frame (x = U, y = W, z = -V)."""
    return np.asarray(points_oct) @ R_ZUP_OCT.T
