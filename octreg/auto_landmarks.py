"""Automatic fovea and optic nerve head (ONH) detection in a retina cloud, no annotation.

Any retina patch (OCT or iiOCT) in its own frame: nothing assumes where the features lie or how
the frame is turned, only a bowl with its sphere centre on the open side. Method:

1. Sphere fit (``fit_sphere``, <= 8000 strided points); the radial residual r = |p - c| - R is
   > 0 away from the centre (deeper); points charted by azimuthal equidistant coordinates uv
   (arc length [m]) about their mean direction from the centre.
2. A robust (Tukey) quartic in uv is taken off r: shape modes and the OCT's flattening leave
   smooth departures (±0.4 mm over a porcine OCT field).
3. r is smoothed on 0.1 mm cells by normalised convolution (Gaussian weighted mean of the
   points: sparse paths are fine). Depressions: maxima of S(0.3 mm) - S(1.2 mm) > 25 µm.
4. Shape, not place, tells them apart: ring medians of the smoothed r out to 1.6 mm give each
   its depth below the surrounding crest and its rim. The ONH is the deepest (300 µm cup in a
   raised rim; the pit: 150 µm, no rim), the fovea the deepest other one 1.6 mm away; each
   >= 50 µm, else LandmarkNotFoundError. The pit lies at the vertex of local quadratics, the
   cup (a flat floor, no vertex) at the centroid of its deeper half.
5. fovea="wire" (porcine eyes have no pit): points > 50 µm above a 0.25 mm background, grouped
   within 3 pitches; groups >= 0.8 mm long, < 0.1 mm across, with a core >= 60 µm high are
   wires (vessels: 40 µm). The star's outer wires are radial: the central wire is the one
   nearest where the lines meet; the middle of its top is the fovea. Paths sparser than the
   wires' width (300 µm) see no line of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, cKDTree

from .errors import LandmarkNotFoundError
from .landmarks import Landmarks
from .sphere import Sphere, _tukey_weights, as_sphere, fit_sphere
from .validation import as_choice, as_points

FOVEA_KINDS, MIN_POINTS = ("pit", "wire"), 100
_FIT_POINTS = 8000         # sphere and trend fits: an evenly strided subsample is enough
_CELL, _FINE = 100e-6, 60e-6          # [m] grid cell (features ~0.5 mm), least fine smoothing
# [m] scales of the depression response, its least value, least depth of a pit or cup
_BLOB, _SURROUND, _MIN_RESPONSE, _MIN_DEPTH = 0.3e-3, 1.2e-3, 25e-6, 50e-6
_RINGS = np.arange(0.0, 1.65e-3, 0.1e-3)    # [m] profile radii; the porcine rim is at 1 mm
_CREST, _ANGLES = _RINGS >= 0.5e-3, np.linspace(0.0, 2 * np.pi, 16, endpoint=False)
# a candidate must be seen all round out to 0.9 mm: between a sparse spiral's coils (1 mm
# apart) the smoothing makes false depressions deeper than the pit
_COVERED, _MIN_COVER = _RINGS <= 0.9e-3, 0.7
# [m] wires: background scale, raised threshold, core half-width, least median core height
_BACKGROUND, _RAISED, _CORE, _WIRE_HEIGHT = 0.25e-3, 50e-6, 40e-6, 60e-6
_WIRE_LENGTH, _WIRE_WIDTH = 0.8e-3, 0.1e-3     # least length, most width
_POWERS = [(i, k - i) for k in range(5) for i in range(k + 1)]     # of the quartic trend


@dataclass(frozen=True)
class Depression:
    """A depression: point (3,) [m] at its floor, uv (2,) [m] in the detector's chart, depth [m]
    of the floor below the surrounding crest, rim [m] the crest above the ring 1.6 mm out."""

    point: np.ndarray
    uv: np.ndarray
    depth: float
    rim: float


@dataclass(frozen=True)
class LandmarkDetection:
    """landmarks; sphere, the fit the residual is taken against; depressions, deepest first
    (the ONH's first); wires (K, 2, 3) [m] the ends of the wires found (fovea="wire")."""

    landmarks: Landmarks
    sphere: Sphere
    depressions: tuple[Depression, ...]
    wires: np.ndarray


def detect_landmarks(points, fovea: str = "pit", sphere: Sphere | None = None) -> Landmarks:
    """Fovea and ONH (3,) [m] found in a retina cloud (N, 3) [m] (``detect``)."""
    return detect(points, fovea, sphere).landmarks


def detect(points, fovea: str = "pit", sphere: Sphere | None = None) -> LandmarkDetection:
    """Find the ONH and the fovea in points (N >= 100, 3) [m] (module docstring). fovea: "pit"
    (the foveal pit) or "wire" (the central fiducial wire of the porcine star); sphere: the
    cloud's fit if already made (None: fitted here). Raises LandmarkNotFoundError."""
    p = as_points(points, "detect_landmarks points", MIN_POINTS)
    kind = as_choice(fovea, "fovea", FOVEA_KINDS)
    sphere = fit_sphere(p[::max(1, len(p) // _FIT_POINTS)]) if sphere is None else \
        as_sphere(sphere, "detect_landmarks sphere")
    s = _Surface(p, sphere)
    onh, pit = _choose(found := s.depressions(), kind == "pit")
    fovea_point, ends = (s.pit_vertex(pit.uv), np.zeros((0, 2, 3))) if kind == "pit" else \
        s.central_wire()
    return LandmarkDetection(Landmarks(fovea_point, s.cup_centre(onh.uv)), sphere, tuple(found),
                             ends)


def _choose(found: list[Depression], want_pit: bool):
    """(ONH, pit or None): the deepest depression and the deepest other one clear of it."""
    deep = [d for d in found if d.depth >= _MIN_DEPTH]
    rest = [d for d in deep[1:] if np.linalg.norm(d.uv - deep[0].uv) > _RINGS[-1]]
    if not deep or (want_pit and not rest):
        what = "an ONH cup and a foveal pit 1.6 mm apart, each" if want_pit else "an ONH cup"
        raise LandmarkNotFoundError(f"detect_landmarks: expected {what} >= 50 µm below the "
                                    f"surrounding crest, found depths "
                                    f"{[round(d.depth * 1e6) for d in found[:3]]} µm")
    return deep[0], (rest[0] if want_pit else None)


class _Grid:
    """The chart's points binned on _CELL cells; ``near``: cells within reach [m] of data."""

    def __init__(self, uv: np.ndarray, reach: float):
        self.lo = uv.min(axis=0) - 2 * _CELL
        self.ij = np.floor((uv - self.lo) / _CELL).astype(int)
        self.shape = tuple(self.ij.max(axis=0) + 3)
        self.flat = np.ravel_multi_index(self.ij.T, self.shape)
        self.near = ndimage.distance_transform_edt(self.binned(1.0) == 0) * _CELL <= reach

    def binned(self, values) -> np.ndarray:
        return np.bincount(self.flat, np.broadcast_to(values, self.flat.shape),
                           minlength=np.prod(self.shape)).reshape(self.shape)

    def smooth(self, values: np.ndarray, sigma: float, weights=1.0) -> np.ndarray:
        """Normalised convolution: Gaussian (sigma [m]) weighted means (cells) of values (N,)."""
        num, den = (ndimage.gaussian_filter(self.binned(a), sigma / _CELL, mode="constant",
                                            truncate=3.0) for a in (weights * values, weights))
        ok = self.near & (den > 1e-9)
        return np.where(ok, num / np.where(ok, den, 1.0), np.nan)

    def sample(self, field: np.ndarray, uv: np.ndarray) -> np.ndarray:
        """Bilinear values (M,) of a cell field at uv (M, 2) [m]; NaN outside or near NaN."""
        return ndimage.map_coordinates(field, ((np.atleast_2d(uv) - self.lo) / _CELL - 0.5).T,
                                       order=1, cval=np.nan)


def _chart(q: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Azimuthal equidistant chart of points q (N, 3) [m] from the centre: (basis (3, 3), rows
    e1, e2 and the pole (their mean direction); uv (N, 2) [m], arc length from the pole)."""
    axis = q.mean(axis=0) / np.linalg.norm(q.mean(axis=0))
    e1 = (e := np.cross(axis, np.eye(3)[np.argmin(np.abs(axis))])) / np.linalg.norm(e)
    basis = np.stack([e1, np.cross(axis, e1), axis])
    local = q @ basis.T
    rho = np.hypot(local[:, 0], local[:, 1])
    return basis, local[:, :2] * (radius * np.arctan2(rho, local[:, 2]) /
                                  np.maximum(rho, 1e-300))[:, None]


def _trend(uv: np.ndarray, r: np.ndarray):
    """The smooth part of the residual: a robust quartic r(uv) [m], as a function of uv."""
    scale, sub = float(np.abs(uv).max()), slice(None, None, max(1, len(r) // _FIT_POINTS))
    u, v = (uv[sub] / scale).T
    A, b, w = np.column_stack([u ** i * v ** j for i, j in _POWERS]), r[sub], 1.0
    for _ in range(10):                # einsum, not BLAS: 15 unknowns, threads only cost here
        Aw = A * np.reshape(w, (-1, 1))
        coef = np.linalg.solve(np.einsum("ni,nj->ij", Aw, A), np.einsum("ni,n->i", Aw, b))
        w = _tukey_weights(b - A @ coef)                      # features get weight 0
    C = np.zeros((5, 5))
    C[tuple(np.array(_POWERS).T)] = coef
    return lambda q: np.polynomial.polynomial.polyval2d(*(np.atleast_2d(q) / scale).T, C)


class _Surface:
    """One cloud in the chart: uv (N, 2) [m], detrended residual flat (N,) [m], pitch [m]
    (sqrt of the area per point, or the nearest-neighbour spacing if larger)."""

    def __init__(self, p: np.ndarray, sphere: Sphere):
        self.center, self.radius, r = sphere.center, sphere.radius, sphere.residuals(p)
        self.basis, self.uv = _chart(p - self.center, self.radius)
        self.trend = _trend(self.uv, r)
        self.flat = r - self.trend(self.uv)                  # features on a flat background
        self.tree = cKDTree(self.uv, balanced_tree=False, compact_nodes=False)   # faster build
        nearest = self.tree.query(self.uv[::max(1, len(p) // 2000)], k=2)[0][:, 1]
        self.pitch = max(float(np.median(nearest)), np.sqrt(ConvexHull(self.uv).volume / len(p)))
        self.grid = _Grid(self.uv, max(1.5 * self.pitch, _CELL))
        self.fine = self.grid.smooth(self.flat, max(_FINE, 0.7 * self.pitch))
        # local quadratics: wide for a vertex (less noise), narrow for a floor (less bias)
        self.wide, self.narrow = max(0.3e-3, 2 * self.pitch), max(0.2e-3, 2 * self.pitch)

    def at(self, uv: np.ndarray, flat: float) -> np.ndarray:
        """Cloud point (3,) [m] at uv (2,) [m] and detrended residual ``flat`` [m]."""
        s = max(float(np.linalg.norm(uv)), 1e-300)
        local = np.append(np.sin(s / self.radius) * uv / s, np.cos(s / self.radius))
        return self.center + (self.radius + flat + float(self.trend(uv)[0])) * (local @ self.basis)

    def depressions(self) -> list[Depression]:
        """Candidate pits and cups (at most 12 by response), deepest first."""
        response = self.grid.smooth(self.flat, _BLOB) - self.grid.smooth(self.flat, _SURROUND)
        f = np.nan_to_num(response, nan=-np.inf)
        peak = (f == ndimage.maximum_filter(f, size=int(2 * _BLOB / _CELL) | 1))
        ij = (c := np.argwhere(peak & (f > _MIN_RESPONSE)))[np.argsort(-f[tuple(c.T)])][:12]
        found = [self._described(self.grid.lo + (k + 0.5) * _CELL) for k in ij]
        return sorted((d for d in found if d is not None), key=lambda d: -d.depth)

    def _described(self, uv: np.ndarray) -> Depression | None:
        rings = uv + _RINGS[:, None, None] * np.column_stack([np.cos(_ANGLES), np.sin(_ANGLES)])
        vals = self.grid.sample(self.fine, rings.reshape(-1, 2)).reshape(len(_RINGS), -1)
        seen = np.isfinite(vals).sum(axis=1) >= len(_ANGLES) // 4
        if not seen[0] or not seen[_CREST].any() or \
                np.isfinite(vals[_COVERED]).mean() < _MIN_COVER:
            return None
        profile = np.nanmedian(np.where(seen[:, None], vals, 0.0), axis=1)
        crest = profile[_CREST & seen]
        return Depression(self.at(uv, profile[0]), uv, float(profile[0] - crest.min()),
                          float(crest[-1] - crest.min()))

    def _quadratic(self, centre: np.ndarray, reach: float) -> np.ndarray:
        """Coefficients (6,) of flat ~ 1, u, v, u², v², uv about centre (2,) within reach [m]."""
        idx = self.tree.query_ball_point(centre, reach)
        d = self.uv[idx] - centre
        A = np.column_stack([np.ones(len(d)), d, d ** 2, d[:, 0] * d[:, 1]])
        return np.linalg.lstsq(A, self.flat[idx], rcond=None)[0]

    def pit_vertex(self, centre: np.ndarray) -> np.ndarray:
        """The pit's floor (3,) [m]: the vertex of local quadratics, recentred up to 3 times."""
        c = self._quadratic(centre, self.wide)
        for _ in range(3):
            H = np.array([[2 * c[3], c[5]], [c[5], 2 * c[4]]])
            step = -np.linalg.solve(H, c[1:3]) if (np.linalg.eigvalsh(H) < 0).all() else 0.0
            if not 0 < np.linalg.norm(step) <= self.wide:
                break                           # no bowl, or its vertex far: keep the centre
            c = self._quadratic(centre := centre + step, self.wide)
        return self.at(centre, self._quadratic(centre, self.narrow)[0])

    def cup_centre(self, start: np.ndarray) -> np.ndarray:
        """The cup's floor (3,) [m] at the centroid of its deeper half (cells holding start)."""
        g, d = self.grid, self._described(start)
        level = float(g.sample(self.fine, start)[0]) - d.depth / 2
        labels = ndimage.label(np.nan_to_num(self.fine, nan=-1.0) >= level)[0]
        k = labels[tuple(np.floor((start - g.lo) / _CELL).astype(int))]
        centre = g.lo + (np.array(ndimage.center_of_mass(labels == k)) + 0.5) * _CELL if k \
            else start
        return self.at(centre, self._quadratic(centre, self.narrow)[0])

    def central_wire(self) -> tuple[np.ndarray, np.ndarray]:
        """(top (3,) [m] at the middle of the central wire, ends (K, 2, 3) [m] of all wires)."""
        lines = self._wires(height := self._heights())
        if not lines:
            raise LandmarkNotFoundError(f"detect_landmarks fovea='wire': expected a raised line "
                                        f">= 0.8 mm long, 60 µm high, found "
                                        f"{(height > _RAISED).sum()} raised points but no line")
        mid, _, _, top = _central(lines)
        return self.at(mid, top), np.array([[self.at(m - h * e, t), self.at(m + h * e, t)]
                                            for m, e, h, t in lines])

    def _heights(self) -> np.ndarray:
        """Height (N,) [m] of every point above a local background, raised points left out."""
        keep, cells = np.ones(len(self.flat)), tuple(self.grid.ij.T)
        for _ in range(2):
            background = self.grid.smooth(self.flat, _BACKGROUND, keep)[cells]
            height = np.nan_to_num(background - self.flat, nan=0.0)
            keep = (height < _RAISED).astype(float)
        return height

    def _wires(self, height: np.ndarray) -> list[tuple]:
        """(middle (2,), direction (2,), half-length, top) [m] of the wires; raised points within
        3 pitches belong together (OCT B-scans lie 4x farther apart than A-scans)."""
        raised = np.flatnonzero(height > _RAISED)
        pairs = cKDTree(self.uv[raised]).query_pairs(3 * self.pitch, output_type="ndarray")
        graph = coo_matrix((np.ones(len(pairs)), pairs.T), shape=(len(raised),) * 2)
        labels = connected_components(graph, directed=False)[1]
        groups = np.split(raised[np.argsort(labels, kind="stable")],
                          np.cumsum(np.bincount(labels))[:-1])
        lines = (self._line(idx, height) for idx in groups if len(idx) >= 4)
        return [line for line in lines if line is not None]

    def _line(self, idx: np.ndarray, height: np.ndarray) -> tuple | None:
        mid, d, half, across = self._extent(idx)
        if 2 * half < _WIRE_LENGTH or across > _WIRE_WIDTH:
            return None
        core = c if len(c := self._core(mid, d, half)) >= 3 else idx   # sparse: may miss it
        if np.median(height[core]) < _WIRE_HEIGHT:
            return None                                 # a vessel, not a wire
        # its ends from its top alone: lower raised points (vessel, noise) would stretch it
        tall = core[height[core] >= 0.75 * np.median(height[core])]
        mid, d, half, _ = self._extent(tall) if len(tall) >= 3 else (mid, d, half, 0.0)
        return mid, d, half, float(np.median(self.flat[tall]))

    def _extent(self, idx: np.ndarray) -> tuple:
        """(middle (2,), direction (2,), half-length, spread across) [m] of points idx."""
        m = self.uv[idx].mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((self.uv[idx] - m).T))
        t = (self.uv[idx] - m) @ evecs[:, 1]
        return (m + evecs[:, 1] * (t.min() + t.max()) / 2, evecs[:, 1], np.ptp(t) / 2,
                float(np.sqrt(max(evals[0], 0.0))))

    def _core(self, mid: np.ndarray, d: np.ndarray, half: float) -> np.ndarray:
        """Indices of the points within _CORE of the segment mid ± half d (uv, [m])."""
        idx = np.asarray(self.tree.query_ball_point(mid, half + _CORE), dtype=int)
        rel = self.uv[idx] - mid
        return idx[(np.abs(rel @ np.array([-d[1], d[0]])) <= _CORE) & (np.abs(rel @ d) <= half)]


def _central(lines: list[tuple]) -> tuple:
    """The line nearest the point where all lines meet (least squares: the star's centre)."""
    mids, dirs = np.array([m for m, *_ in lines]), np.array([d for _, d, *_ in lines])
    A = (P := np.eye(2) - dirs[:, :, None] * dirs[:, None, :]).sum(axis=0)
    meet = np.linalg.solve(A, np.einsum("kij,kj->i", P, mids)) if np.linalg.cond(A) < 1e6 \
        else mids.mean(axis=0)                          # one line, or all parallel
    return min(lines, key=lambda line: np.linalg.norm(
        meet - line[0] - np.clip((meet - line[0]) @ line[1], -line[2], line[2]) * line[1]))
