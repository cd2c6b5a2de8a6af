"""Departures of the retina from the preset sphere (or ellipsoid): low-order shape modes, post-
mortem retinal-detachment blisters and local lesions, as pure functions of eye-frame directions
or tangent coordinates. ``sim.eye.EyeSpec`` adds them to its base radius and its height field,
so the mesh, the planners, the clearance checks and the ground truth all see them.

Shape modes are real spherical harmonics about the fovea: polar angle theta from the eye-frame
-z axis (the fovea direction), azimuth phi = atan2(y, x) (nasal +x). A mode (l, m, a) adds
a * Ybar_lm(theta, phi) to the base radius, Ybar the 4pi-normalised real harmonic (geodesy
convention, no Condon-Shortley phase): its mean square over the whole sphere is 1, so ``a`` is
the mode's RMS radial amplitude [m] over the globe. The value at the fovea is subtracted, so the
fovea stays at the distance ``EyeSpec.radius`` (only zonal terms, m = 0, have one there).

Values, readings of seed 000 and sources: ``assets/eyes/README.md`` (Shape and deformation).
"""

from __future__ import annotations

from dataclasses import dataclass
from math import factorial, sqrt

import numpy as np
from scipy.special import lpmv

from .errors import ConfigurationError

MIN_DEGREE, MAX_DEGREE = 2, 8     # l = 0 is a radius change, l = 1 a shift of the centre


@dataclass(frozen=True)
class Blister:
    """A retinal detachment lifting the retina toward the vitreous: a dome of ``height`` [m] at
    ``center`` (x, y) tangent coordinates [m], falling to zero at ``radius`` [m]."""

    center: tuple[float, float]
    radius: float
    height: float


@dataclass(frozen=True)
class Lesion:
    """A local swelling (height > 0, toward the vitreous) or depression (height < 0): a Gaussian
    of peak ``height`` [m] and standard deviation ``sigma`` [m] at ``center`` (x, y) [m]."""

    center: tuple[float, float]
    sigma: float
    height: float


def check_modes(modes) -> None:
    """Raise ConfigurationError unless every mode is (l, m, amplitude) with MIN_DEGREE <= l <=
    MAX_DEGREE, |m| <= l (integers) and a finite amplitude [m]."""
    for mode in modes:
        ok = len(mode) == 3 and all(isinstance(v, (int, np.integer)) for v in mode[:2])
        if not (ok and MIN_DEGREE <= mode[0] <= MAX_DEGREE and abs(mode[1]) <= mode[0]
                and np.isfinite(mode[2])):
            raise ConfigurationError(
                f"shape_modes: expected (l, m, amplitude [m]) with integers {MIN_DEGREE} <= l <= "
                f"{MAX_DEGREE}, |m| <= l and a finite amplitude, got {mode!r}")


def real_harmonic(n: int, m: int, directions: np.ndarray) -> np.ndarray:
    """4pi-normalised real spherical harmonic (N,) of degree n (the l of a mode) and order m at
    unit eye-frame directions (N, 3), polar axis toward the fovea (-z); cos(m phi) for m >= 0,
    sin(|m| phi) for m < 0."""
    return _harmonic(n, m, *_polar(np.asarray(directions, dtype=float)))


def _polar(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(cos of the polar angle from the fovea, azimuth) (N,) each of unit directions (N, 3)."""
    return np.clip(-u[:, 2], -1.0, 1.0), np.arctan2(u[:, 1], u[:, 0])


def _harmonic(n: int, m: int, cos_theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    k = abs(m)
    norm = sqrt((2.0 if k else 1.0) * (2 * n + 1) * factorial(n - k) / factorial(n + k))
    legendre = (-1.0) ** k * lpmv(k, n, cos_theta)                     # drop the CS phase
    return norm * legendre * (np.cos(k * phi) if m >= 0 else np.sin(k * phi))


def mode_radius(modes, directions: np.ndarray) -> np.ndarray:
    """Radial offset (N,) [m] of the shape modes at unit directions (N, 3), zero at the fovea."""
    u = np.asarray(directions, dtype=float)
    polar, fovea = _polar(u), _polar(np.array([[0.0, 0.0, -1.0]]))       # angles once
    out = np.zeros(len(u))
    for n, m, amplitude in modes:
        out += amplitude * (_harmonic(n, m, *polar) - _harmonic(n, m, *fovea)[0])
    return out


def blister_height(blisters, xy: np.ndarray) -> np.ndarray:
    """Lift (N,) [m] of the retina at tangent coordinates xy (N, 2) [m]: per blister
    height * (1 - (rho/radius)^2)^2 inside its radius (smooth dome, flat at its rim), 0 outside;
    where blisters overlap, the higher one (one pocket of fluid lifts the retina once)."""
    xy = np.asarray(xy, dtype=float)
    h = np.zeros(len(xy))
    for b in blisters:
        s2 = np.sum((xy - np.asarray(b.center)) ** 2, axis=1) / b.radius ** 2
        h = np.maximum(h, b.height * np.clip(1.0 - s2, 0.0, None) ** 2)
    return h


def blister_volume(b: Blister) -> float:
    """Fluid volume [m^3] under a blister on a flat base: the dome's integral, pi a^2 h / 3."""
    return np.pi * b.radius ** 2 * b.height / 3.0


def lesion_height(lesions, xy: np.ndarray) -> np.ndarray:
    """Height (N,) [m] of the lesions (summed Gaussians) at tangent coordinates xy (N, 2) [m]."""
    xy = np.asarray(xy, dtype=float)
    h = np.zeros(len(xy))
    for g in lesions:
        h += g.height * np.exp(-np.sum((xy - np.asarray(g.center)) ** 2, axis=1)
                               / (2.0 * g.sigma ** 2))
    return h
