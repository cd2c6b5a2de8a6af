"""Eyes that are not perfect spheres and that change between diagnosis and surgery.

- ``shaped``: low-order shape modes drawn for a target sphere-fit residual over the scan field;
- ``with_blisters`` / ``moved_blisters``: post-mortem retinal detachments and their mobility
  between the diagnostic OCT and the later iiOCT scan;
- ``deformed``: the surgery-time eye after a change of intraocular pressure (Friedenwald's
  ocular rigidity, a uniform dilation of the globe) and of the lesions' heights;
- ``material_xy`` / ``displacement``: where a diagnosis-time retina point is at surgery.

Material points: a point of the retina keeps its radial line from the eye centre. Shape modes,
blisters and lesions move the retina along that line; the IOP dilation scales everything about
the centre, so the line is kept too. Tangent coordinates of one radial line scale with the eye's
``radius``: at surgery the point of xy is at xy * R_after / R_before (``material_xy``), which is
the same xy within |xy| dR / R (< 5 nm at 5 mm for 10 µm) when only the radius changes a little.
Lateral slip of a detached retina is not modelled.

Every draw takes an explicit ``numpy.random.Generator``; values and sources: assets/eyes/README.md.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .errors import ConfigurationError
from .eye import EyeSpec, Wire, model_eye, porcine
from .eye_shape import Blister, Lesion

FIELD_HALF_EXTENT = 5.0e-3     # [m] the 10 x 10 mm scan field of seed 000's T1 grid
FIELD_SAMPLES = 80             # cells per side: 0.125 mm, far finer than an l <= 4 mode
# Friedenwald (1937), log10(P2/P1) = K (V2 - V1): K = 0.0215 per µL for the human eye
FRIEDENWALD_K = 0.0215e9       # [1/m^3]
_ANTERIOR_LENGTHS = ("axial_length", "cornea_front_radius", "cornea_back_radius",
                     "cornea_thickness", "cornea_semi_aperture", "anterior_chamber",
                     "lens_front_radius", "lens_back_radius", "lens_thickness",
                     "lens_semi_aperture")
_EYE_LENGTHS = ("radius", "pit_depth", "pit_sigma", "cup_radius", "cup_depth", "rim_radius",
                "rim_height", "vessel_height", "vessel_width", "vessel_length")


# --- sphere-fit residual over the scan field -------------------------------------------------

def field_points(spec: EyeSpec, features: bool = False, half_extent: float = FIELD_HALF_EXTENT,
                 n: int = FIELD_SAMPLES) -> np.ndarray:
    """Retina points (n*n, 3) [m] under the centres of an n x n lateral grid of cells over the
    square of half-width ``half_extent`` seen along the visual axis (an area-weighted sample of
    the field); ``features=False`` gives the featureless base (shape modes only)."""
    g = (np.arange(n) + 0.5) * (2.0 * half_extent / n) - half_extent
    lateral = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    xy = spec.radius * lateral / np.sqrt(spec.radius ** 2 - np.sum(lateral ** 2, axis=1))[:, None]
    if features:
        return spec.surface(xy)
    u = spec.directions(xy)
    return spec.base_radius(u)[:, None] * u


def sphere_fit(points: np.ndarray, iterations: int = 20) -> tuple[np.ndarray, float, float]:
    """Eq. 2 of seed 000 as printed (plain least squares of |p - c| - r) on (N, 3) points [m]:
    (centre (3,), radius, RMS residual) [m]; algebraic (Kasa) start, Gauss-Newton steps."""
    p = np.asarray(points, dtype=float)
    a = np.column_stack([2 * p, np.ones(len(p))])
    sol = np.linalg.lstsq(a, np.sum(p ** 2, axis=1), rcond=None)[0]
    c, r = sol[:3], np.sqrt(sol[3] + sol[:3] @ sol[:3])
    for _ in range(iterations):
        d = p - c
        dist = np.linalg.norm(d, axis=1)
        jac = np.column_stack([-d / dist[:, None], -np.ones(len(p))])
        step = np.linalg.lstsq(jac, -(dist - r), rcond=None)[0]
        c, r = c + step[:3], r + step[3]
        if np.linalg.norm(step) < 1e-13:
            break
    res = np.linalg.norm(p - c, axis=1) - r
    return c, float(r), float(np.sqrt(np.mean(res ** 2)))


def shape_residual(spec: EyeSpec, features: bool = False) -> float:
    """RMS residual [m] of the eq.-2 sphere fitted to the retina over the scan field."""
    return sphere_fit(field_points(spec, features))[2]


# --- shape modes ----------------------------------------------------------------------------

def draw_shape_modes(rng: np.random.Generator, spec: EyeSpec, residual: float,
                     degrees: tuple[int, ...] = (2, 3, 4)) -> tuple[tuple[int, int, float], ...]:
    """Modes (l, m, amplitude [m]) for every l in ``degrees`` and |m| >= 2, coefficients
    standard normal, scaled so the featureless ``spec`` with them has sphere-fit RMS
    ``residual`` [m] over the scan field.

    Left out: m = 0, which changes the mean curvature at the fovea (the fitted radius, which
    the presets take from seed 000's iiOCT fit), and m = +-1, which tilts the retina at the
    fovea and moves the fitted centre off the visual axis (the eye frame's z). Terms with
    |m| >= 2 vanish at the fovea with zero slope."""
    if not (np.isfinite(residual) and residual >= 0):
        raise ConfigurationError(f"residual: expected a finite RMS >= 0 m, got {residual!r}")
    lm = [(n, m) for n in degrees for m in range(-n, n + 1) if abs(m) >= 2]
    coef = rng.standard_normal(len(lm))
    if residual == 0:
        return ()

    def modes(scale):
        return tuple((n, m, float(scale * c)) for (n, m), c in zip(lm, coef))

    def gap(scale):
        return shape_residual(dataclasses.replace(spec, shape_modes=modes(scale))) - residual

    if gap(0.0) >= 0:
        raise ConfigurationError(f"shape residual: expected more than the base shape's own "
                                 f"sphere-fit RMS {(gap(0.0) + residual) * 1e6:.2f} µm (an "
                                 f"ellipsoidal eye's), which shape modes cannot lower, or 0 "
                                 f"for no modes; got {residual * 1e6:.2f} µm")
    hi = residual ** 2 / (gap(residual) + residual)            # the linear estimate
    while gap(hi) < 0:
        hi *= 1.5
    return modes(brentq(gap, 0.0, hi, xtol=1e-9 * hi, rtol=1e-12))


def shaped(spec: EyeSpec, rng: np.random.Generator, residual: float) -> EyeSpec:
    """``spec`` with drawn shape modes (replacing its own) of sphere-fit RMS ``residual`` [m]."""
    base = dataclasses.replace(spec, shape_modes=())
    return dataclasses.replace(spec, shape_modes=draw_shape_modes(rng, base, residual))


# --- blisters -------------------------------------------------------------------------------

def _clear_of_onh(spec: EyeSpec, center: np.ndarray, radius: float) -> bool:
    """The retina is held at the disc: a detachment stops at the ONH rim."""
    return float(np.linalg.norm(center - np.asarray(spec.onh))) > spec.rim_radius + radius


def draw_blisters(rng: np.random.Generator, spec: EyeSpec, count: int, radius: float,
                  height: float, spread: float = 0.3,
                  half_extent: float = FIELD_HALF_EXTENT) -> tuple[Blister, ...]:
    """``count`` blisters, centres uniform over the scan field clear of the ONH, radius [m] and
    height [m] each times a log-normal factor exp(N(0, spread^2))."""
    out = []
    while len(out) < count:
        f = np.exp(spread * rng.standard_normal(2))
        a, h, c = radius * f[0], height * f[1], rng.uniform(-half_extent, half_extent, 2)
        if _clear_of_onh(spec, c, a):
            out.append(Blister((float(c[0]), float(c[1])), float(a), float(h)))
    return tuple(out)


def with_blisters(spec: EyeSpec, rng: np.random.Generator, count: int, radius: float,
                  height: float, spread: float = 0.3) -> EyeSpec:
    """``spec`` with ``count`` drawn blisters added to its own (``draw_blisters``)."""
    drawn = draw_blisters(rng, spec, count, radius, height, spread)
    return dataclasses.replace(spec, blisters=spec.blisters + drawn)


def moved_blisters(spec: EyeSpec, rng: np.random.Generator, shift: float,
                   height_change: float) -> EyeSpec:
    """The mobile detachments at a later scan: each centre moves by N(0, shift^2) per axis [m]
    (kept if that would reach the ONH), its height is times exp(N(0, height_change^2)) and its
    radius follows so the fluid volume (radius^2 height, ``eye_shape.blister_volume``) is kept."""
    moved = []
    for b in spec.blisters:
        step, f = shift * rng.standard_normal(2), np.exp(height_change * rng.standard_normal())
        c, a = np.asarray(b.center) + step, b.radius / np.sqrt(f)
        c = c if _clear_of_onh(spec, c, a) else np.asarray(b.center)
        moved.append(Blister((float(c[0]), float(c[1])), float(a), float(b.height * f)))
    return dataclasses.replace(spec, blisters=tuple(moved))


# --- IOP and lesions ------------------------------------------------------------------------

def iop_radius(radius: float, iop_mmhg: float, iop_change_mmhg: float,
               rigidity: float = FRIEDENWALD_K) -> float:
    """Radius [m] of a globe of ``radius`` [m] after an IOP change: Friedenwald's volume change
    dV = log10(P2 / P1) / K [m^3] (K [1/m^3]) on the sphere of the retina, (R^3 + 3 dV/4pi)^(1/3);
    an infinite ``rigidity`` (a rigid phantom) keeps the radius."""
    p2 = iop_mmhg + iop_change_mmhg
    if iop_change_mmhg == 0 or rigidity == np.inf:
        return radius
    if not (iop_mmhg > 0 and p2 > 0 and rigidity > 0):
        raise ConfigurationError(f"IOP: expected P1 = {iop_mmhg!r} and P1 + dP = {p2!r} mmHg > 0 "
                                 f"and a rigidity > 0, got K = {rigidity!r} 1/m^3")
    dv = np.log10(p2 / iop_mmhg) / rigidity
    return float(np.cbrt(radius ** 3 + 3.0 * dv / (4.0 * np.pi)))


def dilated(spec: EyeSpec, scale: float) -> EyeSpec:
    """``spec`` with every length times ``scale`` about the eye centre: surface(scale * xy) of
    the result is scale * surface(xy) of ``spec`` (feature heights scale too: < 0.3 µm here)."""
    s = float(scale)
    lengths = {k: s * getattr(spec, k) for k in _EYE_LENGTHS}

    def pt(xy):
        return (s * xy[0], s * xy[1])

    anterior = dataclasses.replace(spec.anterior, **{k: s * getattr(spec.anterior, k)
                                                     for k in _ANTERIOR_LENGTHS})
    return dataclasses.replace(
        spec, **lengths, onh=pt(spec.onh), anterior=anterior,
        wires=tuple(Wire(pt(w.start), pt(w.end), s * w.diameter) for w in spec.wires),
        fiducials_xy=tuple(pt(f) for f in spec.fiducials_xy),
        semi_axes=None if spec.semi_axes is None else tuple(s * a for a in spec.semi_axes),
        shape_modes=tuple((n, m, s * a) for n, m, a in spec.shape_modes),
        blisters=tuple(Blister(pt(b.center), s * b.radius, s * b.height) for b in spec.blisters),
        lesions=tuple(Lesion(pt(g.center), s * g.sigma, s * g.height) for g in spec.lesions))


def deformed(spec: EyeSpec, iop_change_mmhg: float, iop_mmhg: float = 15.0,
             rigidity: float = FRIEDENWALD_K, lesion_height_change: float = 0.0) -> EyeSpec:
    """The surgery-time eye: dilated for an IOP change from ``iop_mmhg`` by ``iop_change_mmhg``
    (``iop_radius``), each lesion's height changed by ``lesion_height_change`` [m]."""
    r = iop_radius(spec.radius, iop_mmhg, iop_change_mmhg, rigidity)
    out = spec if r == spec.radius else dilated(spec, r / spec.radius)
    if lesion_height_change:
        out = dataclasses.replace(out, lesions=tuple(
            dataclasses.replace(g, height=g.height + lesion_height_change) for g in out.lesions))
    return out


# --- correspondence -------------------------------------------------------------------------

def material_xy(before: EyeSpec, after: EyeSpec, xy: np.ndarray) -> np.ndarray:
    """Tangent coordinates (N, 2) [m] in ``after`` of the material points at xy (N, 2) [m] in
    ``before``: the same radial line from the eye centre (module docstring)."""
    return np.asarray(xy, dtype=float) * (after.radius / before.radius)


def displacement(before: EyeSpec, after: EyeSpec, xy: np.ndarray,
                 wires: bool = True) -> np.ndarray:
    """Displacement (N, 3) [m], eye frame, of the retina points (wire tops with ``wires``) at
    xy (N, 2) [m] of ``before`` to their place in ``after``."""
    return after.surface(material_xy(before, after, xy), wires) - before.surface(xy, wires)


# --- the realistic world's eyes -------------------------------------------------------------

@dataclass(frozen=True)
class ShapeWorld:
    """Shape and diagnosis-to-surgery effects of one eye in a world (SI; sources in
    assets/eyes/README.md). Spreads are log-normal sigmas (dimensionless)."""

    shape_residual: float = 0.0          # [m] sphere-fit RMS of the shape modes over the field
    blister_count: int = 0
    blister_radius: float = 1.0e-3       # [m]
    blister_height: float = 150e-6       # [m]
    blister_spread: float = 0.3
    blister_shift: float = 0.0           # [m] per axis, diagnostic OCT -> iiOCT
    blister_height_change: float = 0.0
    iop_mmhg: float = 15.0               # at the diagnostic OCT
    iop_change_mmhg: float = 0.0         # at surgery minus at diagnosis
    rigidity: float = FRIEDENWALD_K      # [1/m^3]; inf: a rigid shell
    lesions: tuple[Lesion, ...] = ()
    lesion_height_change: float = 0.0    # [m]


REALISTIC = {
    # seed 000's 0.21 mm^2 algebraic residual / 2R; a rigid phantom: no IOP effect, no blisters
    "model_eye": ShapeWorld(shape_residual=11.2e-6, rigidity=np.inf),
    # 1.82 mm^2 / 2R; seed 000: "post-mortem mobile retinal detachments"; IOP 15 -> 30 mmHg
    "porcine": ShapeWorld(shape_residual=85.0e-6, blister_count=3, blister_shift=0.2e-3,
                          blister_height_change=0.3, iop_change_mmhg=15.0),
}


def diagnosis_eye(spec: EyeSpec, world: ShapeWorld, rng: np.random.Generator) -> EyeSpec:
    """The eye at the diagnostic OCT: shape modes, then blisters, drawn in that order."""
    eye = shaped(spec, rng, world.shape_residual)
    eye = with_blisters(eye, rng, world.blister_count, world.blister_radius,
                        world.blister_height, world.blister_spread)
    return dataclasses.replace(eye, lesions=eye.lesions + world.lesions)


def surgery_eye(diagnosis: EyeSpec, world: ShapeWorld, rng: np.random.Generator) -> EyeSpec:
    """The same eye at the iiOCT scan: blisters moved (``moved_blisters``), then ``deformed``."""
    eye = moved_blisters(diagnosis, rng, world.blister_shift, world.blister_height_change)
    return deformed(eye, world.iop_change_mmhg, world.iop_mmhg, world.rigidity,
                    world.lesion_height_change)


def model_eye_shaped(rng: np.random.Generator) -> EyeSpec:
    """``model_eye`` at diagnosis in the realistic world (surgery: ``surgery_eye``)."""
    return diagnosis_eye(model_eye(), REALISTIC["model_eye"], rng)


def porcine_postmortem(rng: np.random.Generator) -> EyeSpec:
    """``porcine`` at diagnosis in the realistic world: shaped, with post-mortem blisters."""
    return diagnosis_eye(porcine(), REALISTIC["porcine"], rng)
