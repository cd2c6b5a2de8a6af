"""Needle-tip localisation in an OCT C-scan (seed 001, section II-C), classical variant.

Seed 001 segments the needle with a 3D U-Net, takes the centre of the segmentation, the
outermost point of the needle mesh as the tip and the B-scan through the centre for display.
``ThresholdTipDetector`` does the same from intensities alone:

1. threshold the volume;
2. remove large flat layers, by one of two rules (``layers``):
   "first" (target board, retina surface): per A-scan, the first bright run (cut at the
   layer's thickness) when its first bright voxel lies within ``layer_tolerance`` of the median
   first-surface depth over ``layer_window``; an 80 um needle is too narrow to move that
   median (keep the window several needle widths wide), so it stays;
   "shadow" (a needle inside layered tissue, where the layers above and beside it are as
   bright as it): metal casts a shadow, tissue does not, so keep only the last bright run of
   the A-scans whose last bright voxel is more than ``layer_tolerance`` shallower than the
   median over ``layer_window`` - the needle's, in air or under the surface; every layer goes.
   Under tissue that run starts at the surface, so only its last ``shadow_band`` is kept (the
   bright metal top is ~3 voxels). A tip resting on a surface loses the part within the
   tolerance of it;
3. connected components (26-connected, ``scipy.ndimage.label``); the needle is the largest
   component with >= ``min_voxels`` voxels and elongation sqrt(l1 / l2) >= ``min_elongation``
   (l1 >= l2 the two largest PCA eigenvalues of its voxel positions in metres);
4. the axis is the principal PCA direction; the tip is the outermost point along it at the end
   farther from the volume border (the needle enters through the border, its tip is inside).

A full seed-001 volume (512 x 1024 x 512) is 268 M voxels, and labelling all of it takes
seconds and gigabytes. With ``coarse_factor`` f > 1 steps 2-3 first run on the f x f x f block
counts of bright voxels (a block is bright when >= ``coarse_fill`` of it is), the needle found
there gives a region of interest (its voxels plus a margin), and the full-resolution steps
2-4 run inside it only. Nothing changes but the extent: clearances are measured to the border
of the whole volume, and when the coarse pass finds no needle the whole volume is searched.

The layer rules and the block counts are in ``octreg.needle_layers``.

Volumes are (U, V, W) arrays in the ``oct`` frame: U lateral fast axis, V depth away from the
scanner, W slow axis; voxel (i, j, k) sits at (i du, j dv, k dw) [m], as in ``cscan_surface``.
Any detector with ``detect(volume, voxel_size) -> TipDetection`` (``TipDetector``), e.g. a
learned one, plugs into ``locate_tip``, which checks input and output.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import ndimage

from .errors import ConfigurationError, InvalidCloudError, NeedleNotFoundError
from .needle_layers import LAYER_RULES, block_counts, flat_layer_mask, shadow_caster_mask
from .validation import as_choice, as_count, as_positive, as_real, as_voxel_size

_CONNECTIVITY = np.ones((3, 3, 3), dtype=bool)


@dataclass(frozen=True)
class TipDetection:
    """A needle tip found in one volume.

    tip: (3,) [m] in the oct frame; tip_voxel: (3,) float voxel indices (tip / voxel_size);
    axis: (3,) unit needle direction, from where it enters toward the tip; n_voxels: voxels of
    the needle segmentation; bscan_w: W index of the B-scan through the needle centre;
    confidence: in [0, 1] (threshold detector: the needle's share of the voxels of all
    needle-like components, 1.0 = unambiguous); elongation: sqrt(l1 / l2) of the needle's PCA;
    entry_clearance: distance [m] of the other end to the volume border (~0 when the needle
    enters through the border; large: the tip end was a guess). NaN: not measured.
    """

    tip: np.ndarray
    tip_voxel: np.ndarray
    axis: np.ndarray
    n_voxels: int
    bscan_w: int
    confidence: float
    elongation: float = math.nan
    entry_clearance: float = math.nan

    def bscan(self, volume: np.ndarray) -> np.ndarray:
        """The (U, V) B-scan through the needle centre, for display."""
        return np.asarray(volume)[:, :, self.bscan_w]


@runtime_checkable
class TipDetector(Protocol):
    """Anything that finds the needle tip in a (U, V, W) volume with voxel size (3,) [m]."""

    def detect(self, volume: np.ndarray, voxel_size) -> TipDetection:
        """Return the tip or raise NeedleNotFoundError."""
        ...


def locate_tip(volume, voxel_size, detector: TipDetector) -> TipDetection:
    """Run ``detector`` on a checked volume and check its answer (a finite tip in the volume)."""
    vol, size = check_volume(volume), as_voxel_size(voxel_size)
    if not isinstance(detector, TipDetector):
        raise ConfigurationError(
            f"locate_tip: expected a TipDetector (with detect(volume, voxel_size)), got "
            f"{type(detector).__name__}")
    found = detector.detect(vol, size)
    if not isinstance(found, TipDetection):
        raise NeedleNotFoundError(
            f"locate_tip: expected a TipDetection from {type(detector).__name__}, got "
            f"{type(found).__name__}")
    extent = (np.array(vol.shape) - 1) * size
    tip = np.asarray(found.tip, dtype=np.float64)
    if tip.shape != (3,) or not np.isfinite(tip).all() or (tip < 0).any() or (tip > extent).any():
        raise NeedleNotFoundError(
            f"locate_tip: expected a tip inside the volume [0, {extent}] m, got {found.tip!r}")
    return found


@dataclass(frozen=True)
class ThresholdTipDetector:
    """Threshold + connected components + PCA tip detector (see the module docstring).

    threshold: intensity of needle voxels (>=); min_voxels; min_elongation (> 1);
    remove_layers: strip large flat layers first; layer_window [m]: lateral size of the
    median that finds them; layer_tolerance [m]: depth band around it; border_voxels: a tip
    end closer than this to the border means the needle crosses the volume (error).
    """

    threshold: float
    min_voxels: int = 50
    min_elongation: float = 3.0
    remove_layers: bool = True
    layers: str = "first"
    shadow_band: float = 15e-6
    layer_window: float = 400e-6
    layer_tolerance: float = 20e-6
    border_voxels: float = 2.0
    coarse_factor: int = 4
    coarse_fill: float = 0.125

    def __post_init__(self):
        """ConfigurationError for any setting of the wrong type or out of range."""
        as_real(self.threshold, "threshold", "a finite intensity")
        for name in ("layer_window", "layer_tolerance", "border_voxels", "shadow_band"):
            as_positive(getattr(self, name), name)
        as_count(self.min_voxels, "min_voxels", 4)
        if not as_real(self.min_elongation, "min_elongation") > 1.0:
            raise ConfigurationError(
                f"min_elongation: expected > 1, got {self.min_elongation!r}")
        if not isinstance(self.remove_layers, (bool, np.bool_)):
            raise ConfigurationError(
                f"remove_layers: expected True or False, got {self.remove_layers!r}")
        as_choice(self.layers, "layers", LAYER_RULES)
        as_count(self.coarse_factor, "coarse_factor (1: no coarse pass)", 1, 8)
        if not as_positive(self.coarse_fill, "coarse_fill", "a share in (0, 1]") <= 1:
            raise ConfigurationError(f"coarse_fill: expected a share in (0, 1], got "
                                     f"{self.coarse_fill!r}")

    def detect(self, volume, voxel_size) -> TipDetection:
        """Find the needle tip in a (U, V, W) volume; raises NeedleNotFoundError."""
        vol, size = check_volume(volume), as_voxel_size(voxel_size)
        bright = vol >= self.threshold
        roi = self._region(bright, size)
        found = None if roi is None else self._search(
            bright[roi], size, self.min_voxels, tuple(s.start for s in roi))
        if found is None or found[0] is None:      # no coarse pass, or it missed the needle
            found = self._search(bright, size, self.min_voxels)
        best, share, (labels, n, parts) = found
        if best is None:
            raise NeedleNotFoundError(self._not_found(int(bright.sum()), labels, n, parts))
        return _tip_of(best, vol.shape, size, share, self.border_voxels)

    def _search(self, bright: np.ndarray, size: np.ndarray, min_voxels: int,
                corner: tuple[int, int, int] = (0, 0, 0)):
        """Steps 2-3 on a (U, V, W) bool mask, the part of the whole volume from voxel
        ``corner`` (3,) int on: (the needle component or None, its share, (labels, count,
        components)) for the error message; components in whole-volume indices and [m]."""
        tolerance = max(self.layer_tolerance, 1.5 * size[1])
        if self.remove_layers and self.layers == "first":
            bright = bright & ~flat_layer_mask(bright, size, self.layer_window, tolerance)
        elif self.remove_layers:
            bright = shadow_caster_mask(bright, size, self.layer_window, tolerance,
                                        max(self.shadow_band, size[1]))
        labels, n = ndimage.label(bright, structure=_CONNECTIVITY)
        parts = _components(labels, size, min_voxels, corner)
        needles = [c for c in parts if c.elongation >= self.min_elongation]
        if not needles:
            return None, 0.0, (labels, n, parts)
        best = max(needles, key=lambda c: c.n_voxels)
        return best, best.n_voxels / sum(c.n_voxels for c in needles), (labels, n, parts)

    def _region(self, bright: np.ndarray, size: np.ndarray) -> tuple[slice, ...] | None:
        """Slices of the full volume around the needle found in the block counts, or None
        (coarse pass off, volume too small, or no needle found). U and W get half a
        ``layer_window`` of margin and V two blocks, or for the shadow rule (which compares the
        deepest bright voxels) the whole depth, so the layer rules see what they see in the
        whole volume."""
        f = int(self.coarse_factor)
        if f == 1 or min(bright.shape) < 16 * f:
            return None
        coarse = block_counts(bright, f) >= self.coarse_fill * f ** 3
        try:
            best, _, _ = self._search(coarse, size * f, max(4, self.min_voxels // f ** 2))
        except ConfigurationError:                 # layer window too small for the blocks
            return None
        if best is None:
            return None
        lateral = int(np.ceil(0.5 * self.layer_window / (f * min(size[0], size[2])))) + 1
        margin = np.array([lateral, 2, lateral])
        lo = np.maximum(best.index.min(axis=0) - margin, 0) * f
        hi = np.minimum((best.index.max(axis=0) + margin + 1) * f, bright.shape)
        if self.layers == "shadow":
            lo[1], hi[1] = 0, bright.shape[1]
        return tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))

    def _not_found(self, n_bright: int, labels: np.ndarray, n: int, parts) -> str:
        sizes = np.sort(np.bincount(labels.ravel())[1:])[::-1][:3].tolist()
        seen = ", ".join(f"{c.n_voxels} voxels with elongation {c.elongation:.1f}"
                         for c in sorted(parts, key=lambda c: -c.n_voxels)[:3])
        return (f"ThresholdTipDetector: expected a needle (>= {self.min_voxels} voxels, "
                f"elongation >= {self.min_elongation}) at threshold {self.threshold}, got "
                f"{n_bright} bright voxels and {n} components"
                f"{' after layer removal' if self.remove_layers else ''}, the largest with "
                f"{sizes} voxels{'; candidates: ' + seen if seen else ''}")


@dataclass(frozen=True)
class _Component:
    points: np.ndarray          # (K, 3) [m]
    index: np.ndarray           # (K, 3) int voxel indices
    centroid: np.ndarray
    axis: np.ndarray
    elongation: float

    @property
    def n_voxels(self) -> int:
        return len(self.points)


def _components(labels: np.ndarray, size: np.ndarray, min_voxels: int,
                corner=(0, 0, 0)) -> list[_Component]:
    """PCA of every labelled component with >= min_voxels voxels of ``labels`` (U, V, W), the
    part of the whole volume from voxel ``corner`` (3,) int on; indices and points [m] are
    the whole volume's."""
    counts = np.bincount(labels.ravel())
    out = []
    for k, sl in enumerate(ndimage.find_objects(labels), start=1):
        if sl is None or counts[k] < min_voxels:
            continue
        idx = np.argwhere(labels[sl] == k) + (np.array([s.start for s in sl]) + corner)
        p = idx * size
        c = p.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((p - c).T))
        elong = math.sqrt(evals[2] / max(evals[1], 1e-30))
        out.append(_Component(points=p, index=idx, centroid=c, axis=evecs[:, 2], elongation=elong))
    return out


def _tip_of(c: _Component, shape, size, share: float, border_voxels: float) -> TipDetection:
    """Outermost points along the axis at both ends; the tip is the one farther from the border."""
    s = (c.points - c.centroid) @ c.axis
    slab = float(np.linalg.norm(size))                     # one voxel diagonal
    ends = [_end(c, s, +1.0, slab), _end(c, -s, -1.0, slab)]
    clear = [_clearance(e / size, shape) for e in ends]
    i_tip = int(np.argmax(clear))
    if clear[i_tip] < border_voxels:
        raise NeedleNotFoundError(
            f"ThresholdTipDetector: expected the needle to end inside the volume, got both ends "
            f"within {border_voxels} voxels of the border (clearances {clear[0]:.1f}, "
            f"{clear[1]:.1f} voxels): the needle crosses the volume")
    tip, entry = ends[i_tip], ends[1 - i_tip]
    axis = c.axis if i_tip == 0 else -c.axis
    entry_clear = float(np.min(np.minimum(entry, (np.array(shape) - 1) * size - entry)))
    return TipDetection(tip=tip, tip_voxel=tip / size, axis=axis, n_voxels=c.n_voxels,
                        bscan_w=int(round(c.centroid[2] / size[2])), confidence=share,
                        elongation=c.elongation, entry_clearance=max(entry_clear, 0.0))


def _end(c: _Component, s: np.ndarray, sign: float, slab: float) -> np.ndarray:
    """Centroid of the voxels within ``slab`` [m] of the extreme projection s.max(), moved
    along the axis to that extreme: the outermost point of the needle at that end."""
    top = s.max()
    cap = c.points[s >= top - slab].mean(axis=0)
    return cap + sign * (top - sign * ((cap - c.centroid) @ c.axis)) * c.axis


def _clearance(index: np.ndarray, shape) -> float:
    """Distance [voxels] of a (3,) float voxel index to the nearest volume face."""
    return float(np.min(np.minimum(index, np.array(shape) - 1 - index)))


def check_volume(volume) -> np.ndarray:
    """A (U, V, W) real-valued, finite volume with at least 2 voxels per axis."""
    vol = np.asarray(volume)
    if vol.ndim != 3 or min(vol.shape) < 2:
        raise InvalidCloudError(
            f"volume: expected a (U, V, W) array with >= 2 voxels per axis, got shape {vol.shape}")
    if vol.dtype == bool or not (np.issubdtype(vol.dtype, np.integer)
                                 or np.issubdtype(vol.dtype, np.floating)):
        raise InvalidCloudError(f"volume: expected integer or float intensities, got {vol.dtype}")
    if np.issubdtype(vol.dtype, np.floating) and not np.isfinite(vol).all():
        raise InvalidCloudError("volume: expected finite intensities, got NaN/inf")
    return vol
