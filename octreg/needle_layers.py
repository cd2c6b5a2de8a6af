"""Layer rules and block counts of the needle-tip detector (``octreg.needle``).

Both rules take the (U, V, W) bool mask of bright voxels and return the voxels to drop
("first") or to keep ("shadow"), judged per A-scan against the median of its neighbours over
a lateral window: see ``octreg.needle`` step 2. ``block_counts`` feeds the detector's coarse
pass.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from .errors import ConfigurationError, InvalidCloudError
from .validation import as_voxel_size

_MEDIAN_TAPS = 15              # taps per axis of the sparse median footprint (speed)
_LAYER_RUN_PERCENTILE = 90     # layer thickness: this percentile of its first-run lengths
LAYER_RULES = ("first", "shadow")


def flat_layer_mask(bright: np.ndarray, voxel_size: np.ndarray, window: float,
                    tolerance: float) -> np.ndarray:
    """(U, V, W) bool: the first bright run of every A-scan that starts on a large flat layer.

    bright: (U, V, W) bool. An A-scan starts on the layer when its first bright voxel is within
    ``tolerance`` [m] of the median first-bright depth over a ``window`` [m] square of A-scans.
    Runs are cut at the layer's thickness (the 90th percentile of their lengths), so a needle
    touching the layer from below keeps all but its top.
    """
    size = _checked(bright, voxel_size, "flat_layer_mask")
    first, any_bright, run = _first_run(bright)
    surface = _local_median(first, size, window, bright.shape)
    on_layer = any_bright & (np.abs(first - surface) * size[1] <= tolerance)
    run &= on_layer[:, None, :]
    if not on_layer.any():
        return run
    # a needle touching the layer extends the run; cut it at the layer's own thickness
    thickness = np.percentile(run.sum(axis=1)[on_layer], _LAYER_RUN_PERCENTILE)
    v = np.arange(bright.shape[1])[None, :, None]
    return run & (v < first[:, None, :] + np.ceil(thickness))


def shadow_caster_mask(bright: np.ndarray, voxel_size: np.ndarray, window: float,
                       tolerance: float, band: float = np.inf) -> np.ndarray:
    """(U, V, W) bool: the last bright run, at most ``band`` [m] of it, of every A-scan that
    ends well above its neighbours' (a shadow caster: the needle).

    bright: (U, V, W) bool. An A-scan casts a shadow when its last bright voxel is more than
    ``tolerance`` [m] shallower than the median last-bright depth over a ``window`` [m]
    square of A-scans.
    """
    size = _checked(bright, voxel_size, "shadow_caster_mask")
    n_v = bright.shape[1]
    first, any_bright, run = _first_run(bright[:, ::-1, :])   # the last run, seen from below
    last, run = n_v - 1 - first, run[:, ::-1, :]                # -1 where none
    ref = _local_median(last, size, window, bright.shape)
    caster = any_bright & ((ref - last) * size[1] > tolerance)
    v = np.arange(n_v)[None, :, None]
    return run & caster[:, None, :] & (v > last[:, None, :] - band / size[1])


def _first_run(bright: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The first bright run of every A-scan of a (U, V, W) bool mask: (first (U, W) int, the
    V index of its first bright voxel (V where none), any_bright (U, W) bool, run (U, V, W)
    bool)."""
    n_v = bright.shape[1]
    any_bright = bright.any(axis=1)
    first = np.where(any_bright, np.argmax(bright, axis=1), n_v)
    v = np.arange(n_v)[None, :, None]
    start = first[:, None, :]
    run = np.logical_and.accumulate(bright | (v < start), axis=1) & (v >= start)
    return first, any_bright, run


def _checked(bright: np.ndarray, voxel_size, name: str) -> np.ndarray:
    """The voxel size (3,) [m] after checking that ``bright`` is a (U, V, W) bool mask."""
    size = as_voxel_size(voxel_size)
    if bright.ndim != 3 or bright.dtype != bool:
        raise InvalidCloudError(
            f"{name}: expected a (U, V, W) bool mask, got {bright.dtype} {bright.shape}")
    return size


def _local_median(depth: np.ndarray, size: np.ndarray, window: float, shape) -> np.ndarray:
    """(U, W) median of per-A-scan depths over a ``window`` [m] square of A-scans."""
    return ndimage.median_filter(depth, footprint=_footprint(size, window, shape),
                                 mode="nearest")


def block_counts(mask: np.ndarray, f: int) -> np.ndarray:
    """(U // f, V // f, W // f) uint16 counts of True voxels in each f x f x f block of a
    (U, V, W) bool mask, 1 <= f <= 15 (a trailing partial block is dropped). Sums of strided
    slices, one axis at a time: several times faster than a reduction over a 6-D view."""
    U, V, W = (n // f for n in mask.shape)
    a = np.ascontiguousarray(mask[:U * f, :V * f, :W * f]).view(np.uint8)
    a = a.reshape(U * f, V * f, W, f)
    s = a[..., 0].copy()                               # <= f per (u, v, w-block)
    for k in range(1, f):
        s += a[..., k]
    t = s[:, 0::f].copy()                              # <= f^2 <= 225: still uint8
    for k in range(1, f):
        t += s[:, k::f]
    out = t[0::f].astype(np.uint16)
    for k in range(1, f):
        out += t[k::f]
    return out


def _footprint(size: np.ndarray, window: float, shape) -> np.ndarray:
    """Sparse (<= _MEDIAN_TAPS per axis) square footprint of ``window`` [m] over (U, W)."""
    axes = []
    for d, n in ((size[0], shape[0]), (size[2], shape[2])):
        half = min(int(round(window / (2 * d))), n - 1)
        if half < 2:
            raise ConfigurationError(
                f"layer_window: expected a window of >= 5 A-scans per lateral axis, got "
                f"{2 * half + 1} ({window} m over {n} A-scans of {d} m); widen it or set "
                f"remove_layers=False")
        taps = np.unique(np.rint(np.linspace(-half, half, min(2 * half + 1, _MEDIAN_TAPS))))
        mask = np.zeros(2 * half + 1, dtype=bool)
        mask[taps.astype(int) + half] = True
        axes.append(mask)
    return np.outer(*axes)
