"""The iiOCT point cloud, eq. 1 of seed 000: p_i = x_i + d_i v_i / |v_i|."""

from __future__ import annotations

import numpy as np

from .errors import InvalidCloudError
from .validation import as_points


def iioct_points(tip_positions, tip_directions, distances) -> np.ndarray:
    """Retina points (N, 3) [m] in the robot frame from N tip poses and measured distances.

    tip_positions: (N, 3) [m]; tip_directions: (N, 3), any non-zero length; distances: (N,)
    [m], finite and >= 0 (drop dropouts before calling).
    """
    x = as_points(tip_positions, "tip_positions")
    v = as_points(tip_directions, "tip_directions")
    try:
        d = np.asarray(distances, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidCloudError(f"distances: expected (N,) numbers [m], got {distances!r:.200}") \
            from None
    if v.shape != x.shape or d.shape != (len(x),):
        raise InvalidCloudError(
            f"iioct_points: expected positions (N, 3), directions (N, 3), distances (N,), got "
            f"{x.shape}, {v.shape}, {d.shape}")
    if not np.isfinite(d).all() or (d < 0).any():
        raise InvalidCloudError("iioct_points: expected finite distances >= 0 (remove dropouts)")
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    if (norm == 0).any():
        raise InvalidCloudError("iioct_points: expected non-zero tip directions")
    return x + d[:, None] * v / norm                       # eq. 1
