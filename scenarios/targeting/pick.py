"""The surgeon's pick of each site in the diagnostic OCT (the rig's side, like ``annotator``).

The surgeon finds the site by its anatomy in the displayed volume: the simulated click lands
where the site is displayed (``OctTruth.world_to_image``: the one use of the truth, standing
in for the surgeon's eye), off by N(0, pick_noise) per lateral axis. The pick then snaps to the
nearest A-scan with a segmented surface and takes its surface point, as a picking tool on a
segmented volume does: the B-scan spacing quantises the slow axis, and the surface's depth is
the segmentation's, errors included."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import ConfigurationError

SNAP_PITCHES = 2.0          # a click snaps at most this many A-scan diagonals to a surface


@dataclass(frozen=True)
class Picks:
    """index (K,): the picked surface points in the OCT cloud; pixels (K, 3) int their (u, v,
    w) voxels; points (K, 3) [m] z-up, in the pipeline's source frame (field scale applied);
    clicks (K, 2) [m]: where the clicks landed, oct-frame (U, W)."""

    index: np.ndarray
    pixels: np.ndarray
    points: np.ndarray
    clicks: np.ndarray


def displayed(cscan, world_points: np.ndarray) -> np.ndarray:
    """(K, 3) oct-frame points [m] where world points are displayed (NaN outside the field)."""
    return cscan.truth.world_to_image(world_points)


def pick(oct_cloud, scale: np.ndarray, shown: np.ndarray, rng: np.random.Generator,
         noise: float) -> Picks:
    """Clicks at the displayed sites ``shown`` (K, 3) oct-frame [m], N(0, noise [m]) per
    lateral axis, each snapped to the nearest segmented A-scan. ConfigurationError for a site
    outside the imaged field."""
    outside = ~np.all(np.isfinite(shown), axis=1)
    if outside.any():
        raise ConfigurationError(f"targeting.sites: {int(outside.sum())} site(s) lie outside the "
                         f"diagnostic OCT's field (no A-scan shows them); expected sites "
                         f"within oct.field_mm of the fovea")
    clicks = shown[:, [0, 2]] + rng.normal(0.0, noise, (len(shown), 2))
    du, _, dw = oct_cloud.cscan.voxel_size
    lateral = oct_cloud.pixels[:, [0, 2]] * np.array([du, dw])
    snap, index = cKDTree(lateral).query(clicks)
    far = np.flatnonzero(snap > SNAP_PITCHES * np.hypot(du, dw))
    if len(far):
        raise ConfigurationError(f"targeting.sites: site(s) {far.tolist()} clicked "
                                 f"{snap[far].max() * 1e6:.0f} µm from the nearest A-scan with "
                                 f"a segmented surface (none segmented there); expected sites "
                                 f"on the imaged retina")
    pixels, points = oct_cloud.pixels[index], oct_cloud.points[index] * np.asarray(scale)
    return Picks(index, pixels, points, clicks)
