"""Beams through the scene: Snell refraction at the refracting surfaces, then the first surface
of the retina group, with the optical path length (OPL) sum n_i d_i measured from the pivot.

A closed-sky beam starts ``BACKOFF`` before the pivot (the pivot is virtual, inside the eye)
and must cross every surface of ``AnteriorSegment.surfaces()`` in order; a beam that misses one
(outside an aperture: the iris or the limbus stops it) or is totally internally reflected gives
an empty A-scan. The segment after the last surface is kept: it carries the A-scan's depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..eye import AnteriorSegment
from ..eye_model import GROUP_RETINA
from .cast import find_geom

BACKOFF = 50e-3          # [m] closed-sky beams start this far before the pivot, in air


def refract(d: np.ndarray, normal: np.ndarray, n1: float, n2: float):
    """Snell's law in vector form for unit directions d (N, 3) at unit normals (N, 3) of either
    orientation, from index n1 into n2.

    Returns (refracted unit directions (N, 3), total internal reflection mask (N,)); the
    direction is NaN where TIR. t = eta d + (eta c - sqrt(k)) m with m the normal facing the
    beam, c = -d.m, eta = n1 / n2, k = 1 - eta^2 (1 - c^2).
    """
    d, normal = np.atleast_2d(d), np.atleast_2d(normal)
    c = -np.einsum("ij,ij->i", d, normal)
    m = np.where((c < 0)[:, None], -normal, normal)
    c = np.abs(c)
    eta = n1 / n2
    k = 1.0 - eta * eta * (1.0 - c * c)
    tir = k < 0
    with np.errstate(invalid="ignore"):
        t = eta * d + (eta * c - np.sqrt(k))[:, None] * m
    t[tir] = np.nan
    return t / np.linalg.norm(t, axis=1, keepdims=True), tir


@dataclass(frozen=True)
class Traced:
    """Beams after the optics, (N, ...) [m], world frame.

    origin, direction: last segment (NaN where the beam was stopped in the optics); opl0: OPL at
    origin; n_last: index of the last medium; dist: distance along it to the first surface of
    the retina group (NaN: none); geom: MuJoCo id of that geom (-1: none).
    """

    origin: np.ndarray
    direction: np.ndarray
    opl0: np.ndarray
    n_last: float
    dist: np.ndarray
    geom: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """Surface points (N, 3) [m] (NaN: none)."""
        return self.origin + self.dist[:, None] * self.direction

    @property
    def opl(self) -> np.ndarray:
        """OPL from the pivot to the surface (N,) [m] (NaN: none)."""
        return self.opl0 + self.n_last * self.dist


def trace(caster, origins: np.ndarray, dirs: np.ndarray,
          anterior: AnteriorSegment | None = None, normals: str = "smooth") -> Traced:
    """Cast beams (N, 3) [m] from the pivot through the optics of ``anterior`` (None: open sky,
    straight beams in air) to the first surface of the retina group."""
    o, d = np.array(origins, dtype=float), np.array(dirs, dtype=float)
    opl, n_last = np.zeros(len(o)), 1.0
    if anterior is not None:
        o, opl = o - BACKOFF * d, opl - BACKOFF
        o, d, opl, n_last = _through_optics(caster, o, d, opl, anterior, normals)
    alive = np.flatnonzero(np.isfinite(d[:, 0]))
    dist, geom = np.full(len(o), np.nan), np.full(len(o), -1, dtype=np.int32)
    if len(alive):
        dist[alive], geom[alive] = caster.cast_group(GROUP_RETINA, o[alive], d[alive])
    return Traced(o, d, opl, n_last, dist, geom)


def _through_optics(caster, o, d, opl, anterior: AnteriorSegment, normals: str):
    """Refract at each surface in order; stopped beams get NaN origin and direction."""
    surfaces = anterior.surfaces()
    for name, _, _, _, n1, n2 in surfaces:
        alive = np.flatnonzero(np.isfinite(d[:, 0]))
        if not len(alive):
            break
        t, nrm = caster.cast_surface(find_geom(caster.model, name), o[alive], d[alive], normals)
        o[alive] = o[alive] + t[:, None] * d[alive]
        opl[alive] += n1 * t
        new_d, _ = refract(d[alive], nrm, n1, n2)
        new_d[np.isnan(t)] = np.nan                         # missed the surface's aperture
        d[alive] = new_d
    stopped = np.isnan(d[:, 0])
    o[stopped], opl[stopped] = np.nan, np.nan
    return o, d, opl, surfaces[-1][5]
