"""Scan trajectories of seed 000 (Fig. 3): T1 and T2 at spacings S1–S3.

T1: a 10 x 10 mm serpentine grid centred on the fovea (the ONH in its periphery).
T2: a 5 x 5 mm grid on the fovea, a 2 x 2 mm grid on the ONH and a spiral from the fovea,
    5 coils out to 5 mm radius.
Spacing S is both the distance between grid lines and between consecutive samples along the
path (the robot moves at S x rate). Patterns are 2-D, in the tangent plane of the retina at the
fovea (eye-frame x, y [m]); ``plan`` lifts them to tip poses.

Seed 000 derives S2 and S3 by subsampling the dense S1 acquisition; ``subsample`` does that,
``pattern(..., spacing)`` acquires at the spacing directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError, UnknownNameError
from .frames import apply, as_transform

SPACINGS = {"S1": 50e-6, "S2": 150e-6, "S3": 300e-6}
TRAJECTORIES = ("T1", "T2")
SPIRAL_COILS = 5
SPIRAL_RADIUS = 5e-3


@dataclass(frozen=True)
class Pattern:
    """Samples along a path: xy (N, 2) [m] in the order driven; line (N,) id of the grid line
    or spiral each sample lies on; row (N,) the line's row within its grid (-1 on the spiral);
    index (N,) sample number along the line; path_length [m] including the hops between lines."""

    name: str
    spacing: float
    xy: np.ndarray
    line: np.ndarray
    row: np.ndarray
    index: np.ndarray
    path_length: float

    def acquisition_time(self, speed: float) -> float:
        """Time [s] to drive the path at ``speed`` [m/s]."""
        return self.path_length / speed


def spacing_value(name: str) -> float:
    """S1/S2/S3 -> metres; raises UnknownNameError naming the choices."""
    if name not in SPACINGS:
        raise UnknownNameError(f"unknown spacing {name!r}; expected one of {sorted(SPACINGS)}")
    return SPACINGS[name]


def pattern(name: str, spacing: float, onh_xy) -> Pattern:
    """The T1 or T2 pattern at ``spacing`` [m] (0 < spacing <= 2 mm, T2's smallest grid);
    onh_xy: (2,) ONH centre [m] (for T2's patch)."""
    if name not in TRAJECTORIES:
        raise UnknownNameError(f"unknown trajectory {name!r}; expected one of {TRAJECTORIES}")
    if not (np.isfinite(spacing) and 0 < spacing <= 2e-3):
        raise ConfigurationError(f"spacing: expected in (0, 2e-3] m, got {spacing!r}")
    onh = np.asarray(onh_xy, dtype=float)
    if onh.shape != (2,) or not np.isfinite(onh).all():
        raise ConfigurationError(f"onh_xy: expected a finite (2,) position [m], got {onh_xy!r}")
    if name == "T1":
        parts = [_grid(np.zeros(2), 10e-3, spacing)]
    else:
        parts = [_grid(np.zeros(2), 5e-3, spacing), _grid(onh, 2e-3, spacing), _spiral(spacing)]
    return _join(name, spacing, parts)


def subsample_mask(dense: Pattern, spacing: float) -> tuple[np.ndarray, int]:
    """(mask (N,), k): every k-th row and every k-th sample of a dense pattern, k = spacing /
    dense spacing (the spiral keeps every k-th sample)."""
    k = int(round(spacing / dense.spacing))
    if k < 1 or abs(k * dense.spacing - spacing) > 1e-9:
        raise ConfigurationError(f"subsample: expected a spacing that is a whole multiple of "
                                 f"the dense {dense.spacing} m, got {spacing} m")
    return (dense.index % k == 0) & ((dense.row % k == 0) | (dense.row < 0)), k


def subsample(dense: Pattern, spacing: float) -> Pattern:
    """The dense pattern thinned to ``spacing``, the kept rows driven serpentine."""
    keep, k = subsample_mask(dense, spacing)
    order = np.flatnonzero(keep)
    for lid in np.unique(dense.line[keep]):
        sel = np.flatnonzero(dense.line[order] == lid)
        row = dense.row[order[sel[0]]]
        if row >= 0 and (row % 2) != (row // k) % 2:         # keep the kept rows serpentine
            order[sel] = order[sel][::-1]
    xy = dense.xy[order]
    length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return Pattern(dense.name, spacing, xy, dense.line[order], dense.row[order] // np.where(
        dense.row[order] >= 0, k, 1), dense.index[order] // k, length)


def _grid(center: np.ndarray, side: float, spacing: float):
    """Serpentine lines (list of (n, 2) arrays) of a side x side grid, lines along x."""
    n = int(round(side / spacing)) + 1
    coords = np.linspace(-side / 2, side / 2, n)
    lines = []
    for j, y in enumerate(coords):
        xs = coords if j % 2 == 0 else coords[::-1]
        lines.append(center + np.column_stack([xs, np.full(n, y)]))
    return lines


def _spiral(spacing: float):
    """Archimedean spiral r = b theta from the fovea, SPIRAL_COILS coils to SPIRAL_RADIUS,
    sampled every ``spacing`` of arc length."""
    theta_max = 2 * np.pi * SPIRAL_COILS
    b = SPIRAL_RADIUS / theta_max
    theta = np.linspace(0.0, theta_max, 20001)
    ds = b * np.sqrt(theta ** 2 + 1.0)
    s = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(theta))])
    t = np.interp(np.arange(0.0, s[-1] + 1e-12, spacing), s, theta)
    return [np.column_stack([b * t * np.cos(t), b * t * np.sin(t)])]


def _join(name: str, spacing: float, parts) -> Pattern:
    lines = [line for part in parts for line in part]
    rows = [r if len(part) > 1 else -1 for part in parts for r in range(len(part))]
    xy = np.vstack(lines)
    length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return Pattern(name, spacing, xy,
                   np.concatenate([np.full(len(l), i) for i, l in enumerate(lines)]),
                   np.concatenate([np.full(len(l), r) for l, r in zip(lines, rows)]),
                   np.concatenate([np.arange(len(l)) for l in lines]), length)


def plan(p: Pattern, T_world_eye: np.ndarray, standoff: float = 3e-3,
         nominal_radius: float = 10e-3, rcm_world=None,
         beam=None) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions and unit beam directions (N, 3) in the world for a pattern.

    The pattern is projected along the visual axis onto a sphere of ``nominal_radius`` [m]
    about the eye centre (seed 000: 10 mm), and the tip is placed ``standoff`` [m] before that
    point along the beam. The beam is along the line RCM -> point under an RCM at
    ``rcm_world`` (3,), a fixed world direction ``beam`` (3,) if given (a probe held upright),
    else radial. T_world_eye: (4, 4) rigid.
    """
    T_world_eye = as_transform(T_world_eye, "T_world_eye")
    target = apply(T_world_eye, _on_sphere(p.xy, nominal_radius))
    if rcm_world is not None:
        beam = target - np.asarray(rcm_world, dtype=float)
    elif beam is not None:
        beam = np.broadcast_to(np.asarray(beam, dtype=float), target.shape).copy()
    else:
        beam = target - T_world_eye[:3, 3]
    beam /= np.linalg.norm(beam, axis=1, keepdims=True)
    return target - standoff * beam, beam


def _on_sphere(xy: np.ndarray, radius: float) -> np.ndarray:
    """Eye-frame points (N, 3) [m] below lateral positions xy (N, 2) on the sphere of
    ``radius`` [m] about the eye centre (the fovea side, z < 0)."""
    reach = float(np.max(np.linalg.norm(xy, axis=1)))
    if not (np.isfinite(radius) and radius > reach):
        raise ConfigurationError(f"nominal_radius: expected > {reach} m (the pattern's reach "
                                 f"from the fovea), got {radius!r}")
    return np.column_stack([xy, -np.sqrt(radius ** 2 - np.sum(xy ** 2, axis=1))])
