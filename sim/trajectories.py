"""Scan trajectories of seed 000 (Fig. 3): T1 and T2 at spacings S1–S3, and the shorter
designs its discussion proposes.

T1: a 10 x 10 mm serpentine grid centred on the fovea (the ONH in its periphery).
T2: a 5 x 5 mm grid on the fovea, a 2 x 2 mm grid on the ONH and a spiral from the fovea,
    5 coils out to 5 mm radius.
T3: "small patches over the fovea and the ONH" (seed 000): 2 x 2 mm grids on each, and a ring
    about the fovea through the ONH's distance, which ties the two and spans the cap that
    the sphere fit and the rotation about the eye centre need.
R1: a sparse scan "gathered during the vitrectomy": straight strokes from the fovea through
    R1_STROKES points drawn uniformly in the 10 mm disc about it (a ``numpy.random.Generator``),
    passing the ONH halfway: the landmarks of the initial alignment lie on the path.
csv: a user's path, (K, 2) eye-frame x, y [m] waypoints joined by straight lines.
Spacing S is both the distance between grid lines and between consecutive samples along the
path (the robot moves at S x rate). Patterns are 2-D, in the tangent plane of the retina at the
fovea (eye-frame x, y [m]); ``plan`` lifts them to tip poses ``standoff`` before the eye's
actual retina along the beam, never nearer than the instrument's ``SAFETY_MARGIN``.

Seed 000 derives S2 and S3 by subsampling the dense S1 acquisition; ``subsample`` does that,
``pattern(..., spacing)`` acquires at the spacing directly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError, UnknownNameError
from .eye import EyeSpec
from .frames import apply, as_transform

SPACINGS = {"S1": 50e-6, "S2": 150e-6, "S3": 300e-6}
TRAJECTORIES = ("T1", "T2", "T3", "R1", "csv")
SUBSAMPLED = ("T1", "T2")   # the designs a dense S1 scan holds (``subsample``)
SPIRAL_COILS = 5
SPIRAL_RADIUS = 5e-3
PATCH = 2e-3                # [m] side of T3's (and T2's) ONH patch and of T3's fovea patch
R1_STROKES, R1_RADIUS = 8, 5e-3
# The smallest standoff [m] a path may ask for (scenario key ``trajectory.safety_margin_mm``):
# the probe's end face (Ø 0.5 mm, assets/instruments/iioct_probe/README.md) reaches up to its
# radius nearer a sloped retina than its centre; within that radius the retina can rise by the
# ONH cup and its rim (300 + 60 µm, sim.eye / assets/eyes/README.md); the robot repeats to
# 5 µm (seed 000: Meca500): 0.25 + 0.36 + 0.005 mm. Measured: docs/notes.md#safety-margin.
SAFETY_MARGIN = 0.615e-3
BRACKET = 1.5e-3            # [m] the retina lies within this of the featureless one along a beam
ROOT_TOL = 1e-9             # [m] the beam-retina crossing, to 1 nm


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


def pattern(name: str, spacing: float, onh_xy, rng: np.random.Generator | None = None,
            waypoints=None) -> Pattern:
    """The named pattern at ``spacing`` [m] (0 < spacing <= 2 mm, the smallest grid); onh_xy:
    (2,) ONH centre [m] (T2's and T3's patch, T3's ring); rng: R1's strokes; waypoints:
    (K >= 2, 2) [m], the csv path."""
    if name not in TRAJECTORIES:
        raise UnknownNameError(f"unknown trajectory {name!r}; expected one of {TRAJECTORIES}")
    if not (np.isfinite(spacing) and 0 < spacing <= 2e-3):
        raise ConfigurationError(f"spacing: expected in (0, 2e-3] m, got {spacing!r}")
    onh = np.asarray(onh_xy, dtype=float)
    if onh.shape != (2,) or not np.isfinite(onh).all():
        raise ConfigurationError(f"onh_xy: expected a finite (2,) position [m], got {onh_xy!r}")
    return _join(name, spacing, _parts(name, spacing, onh, rng, waypoints))


def _parts(name: str, spacing: float, onh: np.ndarray, rng, waypoints) -> list:
    """The pattern's parts: lists of (n, 2) lines."""
    if name == "T1":
        return [_grid(np.zeros(2), 10e-3, spacing)]
    if name == "T2":
        return [_grid(np.zeros(2), 5e-3, spacing), _grid(onh, PATCH, spacing), _spiral(spacing)]
    if name == "T3":
        return [_grid(np.zeros(2), PATCH, spacing), _grid(onh, PATCH, spacing),
                _ring(float(np.linalg.norm(onh)), np.arctan2(onh[1], onh[0]), spacing)]
    if name == "R1":
        if not isinstance(rng, np.random.Generator):
            raise ConfigurationError(f"R1: expected a numpy.random.Generator for its strokes, "
                                     f"got {rng!r}")
        drawn = _disc_points(rng, R1_STROKES, R1_RADIUS)
        half = R1_STROKES // 2
        return [[_polyline(np.vstack([np.zeros((1, 2)), drawn[:half], onh[None], drawn[half:]]),
                           spacing)]]
    return [[_polyline(_waypoints(waypoints), spacing)]]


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


def _ring(radius: float, start: float, spacing: float):
    """A circle of ``radius`` [m] about the fovea from the angle ``start`` [rad], sampled every
    ``spacing`` of arc."""
    if not radius > 0:
        raise ConfigurationError(f"T3: expected the ONH away from the fovea, got it at {radius}")
    n = max(int(np.ceil(2 * np.pi * radius / spacing)), 3)
    t = start + np.arange(n) * (2 * np.pi / n)
    return [radius * np.column_stack([np.cos(t), np.sin(t)])]


def _disc_points(rng: np.random.Generator, n: int, radius: float) -> np.ndarray:
    """(n, 2) points uniform in the disc of ``radius`` [m] about the fovea."""
    r, t = radius * np.sqrt(rng.random(n)), 2 * np.pi * rng.random(n)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


def _polyline(waypoints: np.ndarray, spacing: float) -> np.ndarray:
    """Samples every ``spacing`` [m] of arc along the polyline through (K, 2) waypoints."""
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(waypoints, axis=0), axis=1))])
    at = np.arange(0.0, s[-1] + 1e-12, spacing)
    return np.column_stack([np.interp(at, s, waypoints[:, k]) for k in range(2)])


def _waypoints(waypoints) -> np.ndarray:
    w = np.asarray(waypoints if waypoints is not None else np.zeros((0, 2)), dtype=float)
    if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2 or not np.isfinite(w).all():
        raise ConfigurationError(f"csv: expected (K >= 2, 2) finite waypoints [m], got shape "
                                 f"{w.shape}")
    if not np.linalg.norm(np.diff(w, axis=0), axis=1).sum() > 0:
        raise ConfigurationError("csv: expected waypoints that span a path, got one point")
    return w


def _join(name: str, spacing: float, parts) -> Pattern:
    lines = [line for part in parts for line in part]
    rows = [r if len(part) > 1 else -1 for part in parts for r in range(len(part))]
    xy = np.vstack(lines)
    length = float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum())
    return Pattern(name, spacing, xy,
                   np.concatenate([np.full(len(ln), i) for i, ln in enumerate(lines)]),
                   np.concatenate([np.full(len(ln), r) for ln, r in zip(lines, rows)]),
                   np.concatenate([np.arange(len(ln)) for ln in lines]), length)


def plan(p: Pattern, eye: EyeSpec, T_world_eye: np.ndarray, standoff: float = 3e-3,
         rcm_world=None, beam=None,
         safety_margin: float = SAFETY_MARGIN) -> tuple[np.ndarray, np.ndarray]:
    """Tip positions and unit beam directions (N, 3) in the world for a pattern over ``eye``.

    Each sample's lateral position (eye-frame x, y) is projected along the visual axis onto
    the eye's featureless retina; the beam line through that point (along the line RCM ->
    point under an RCM at ``rcm_world`` (3,), a fixed world direction ``beam`` (3,) if given
    (a probe held upright), else radial) meets the actual retina (pit, ONH, vessels, wires:
    ``EyeSpec.surface``) at S, and the tip is placed ``standoff`` [m] before S along the beam:
    what the fibre then measures. T_world_eye: (4, 4) rigid, where the scene puts the eye.
    Raises ConfigurationError for a standoff below ``safety_margin`` [m].
    """
    check_standoff(standoff, safety_margin)
    T_world_eye = as_transform(T_world_eye, "T_world_eye")
    ref = _on_base(p.xy, eye)
    R = T_world_eye[:3, :3]
    if rcm_world is not None:
        b = ref - (np.asarray(rcm_world, dtype=float) - T_world_eye[:3, 3]) @ R
    elif beam is not None:
        b = np.broadcast_to(np.asarray(beam, dtype=float) @ R, ref.shape).copy()
    else:
        b = ref.copy()
    b /= np.linalg.norm(b, axis=1, keepdims=True)
    hit = _onto_retina(eye, ref, b)
    return apply(T_world_eye, hit - standoff * b), b @ R.T


def check_standoff(standoff: float, safety_margin: float = SAFETY_MARGIN) -> None:
    """Raise ConfigurationError unless 0 <= safety_margin <= standoff [m], both finite."""
    if not (np.isfinite(safety_margin) and safety_margin >= 0):
        raise ConfigurationError(f"safety_margin: expected a finite distance >= 0 m, got "
                                 f"{safety_margin!r}")
    if not (np.isfinite(standoff) and standoff > 0 and standoff >= safety_margin):
        raise ConfigurationError(
            f"standoff: expected >= the instrument's safety margin {safety_margin * 1e3:.3f} mm "
            f"(the tip's clearance from the retina), got {standoff * 1e3:.3f} mm")


def _on_base(xy: np.ndarray, eye: EyeSpec) -> np.ndarray:
    """Eye-frame points (N, 3) [m] below lateral positions xy (N, 2) on the eye's featureless
    retina (sphere or ellipsoid about the eye centre, the fovea side, z < 0)."""
    a, b, c = eye.semi_axes if eye.semi_axes is not None else (eye.radius,) * 3
    reach = float(np.max(np.sum((xy / np.array([a, b])) ** 2, axis=1)))
    if not reach < 1.0:
        raise ConfigurationError(f"pattern: expected lateral positions inside the eye (radius "
                                 f"{eye.radius} m), got one at "
                                 f"{float(np.max(np.linalg.norm(xy, axis=1)))} m")
    return np.column_stack([xy, -c * np.sqrt(1.0 - np.sum((xy / np.array([a, b])) ** 2,
                                                          axis=1))])


def _onto_retina(eye: EyeSpec, ref: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Where the lines ref + t b (N, 3) (eye frame, b unit, pointing into the retina) cross
    the actual retina: a root of its radial gap in t in [-BRACKET, BRACKET] by Illinois regula
    falsi (bracketed, so it converges at the wires' step edges too)."""
    def gap(t, i):                               # > 0 beyond the retina
        return -eye.radial_gap(ref[i] + t[:, None] * b[i])

    idx = np.arange(len(ref))
    lo, hi = np.full(len(ref), -BRACKET), np.full(len(ref), BRACKET)
    f_lo, f_hi = gap(lo, idx), gap(hi, idx)
    if not (np.all(f_lo < 0) and np.all(f_hi > 0)):
        bad = int(np.flatnonzero(~((f_lo < 0) & (f_hi > 0)))[0])
        raise ConfigurationError(f"plan: expected every beam to cross the retina within "
                                 f"{BRACKET * 1e3} mm of the pattern point, sample {bad} does "
                                 f"not (grazing beam)")
    t = hi.copy()
    for _ in range(100):
        if len(idx) == 0:
            break
        c = hi[idx] - f_hi[idx] * (hi[idx] - lo[idx]) / (f_hi[idx] - f_lo[idx])
        f_c = gap(c, idx)
        flip = f_c * f_hi[idx] < 0
        lo[idx] = np.where(flip, hi[idx], lo[idx])
        f_lo[idx] = np.where(flip, f_hi[idx], 0.5 * f_lo[idx])
        hi[idx], f_hi[idx], t[idx] = c, f_c, c
        idx = idx[(np.abs(f_c) > ROOT_TOL) & (np.abs(hi[idx] - lo[idx]) > ROOT_TOL)]
    return ref + t[:, None] * b
