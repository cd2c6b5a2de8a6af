"""OCT volumes of a calibration scene (``sim.calibration.scene``): the needle, the board or the
open-sky retina, with Snell refraction at the ILM; ``image_at`` moves the needle there first.

Each beam of the scanner is cast in air against ``VISIBLE_GROUPS`` (for the retina: its ILM
and the other groups); its first surface sets the A-scan as in ``sim.oct``: metal (needle,
board: a bright top, a shadow below) or tissue (the ILM: the retinal layers of
``sim.oct.volume`` with depth = OPL / n_tissue). A needle above the retina therefore shadows
it. At the retina every beam is also refracted at the ILM (air n = 1 into n_tissue, smooth
mesh normals) and cast on to the needle or the RPE: where the needle lies
below the ILM its bright top is drawn at OPL = OPL(ILM) + n_tissue * distance and shadows the
layers under it - the tip below the ILM is displayed deeper than it is (seed 001, Fig. 1b).

Two truths come with a retina volume: ``truth`` (the beams in air, to the first surface) maps
points above the ILM, ``tissue`` (the refracted beams from the ILM, to the needle or the RPE)
maps points below it; ``sim.calibration.truth.displayed`` picks the right one.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import OctError
from ..oct.cast import embree_caster
from ..oct.cscan import CScan
from ..oct.spec import ScannerSpec
from ..oct.trace import refract
from ..oct.truth import OctTruth
from ..oct.volume import KIND_METAL, KIND_TISSUE, N_RETINA, fill
from ..servo import ServoResult
from .scene import (
    GROUP_FIXTURES,
    GROUP_INSTRUMENTS,
    VISIBLE_GROUPS,
    CalibScene,
    move_to,
)

OCCLUDERS = (GROUP_INSTRUMENTS, GROUP_FIXTURES)      # what can hide the retina from the OCT


@dataclass(frozen=True, eq=False)
class CalibCScan(CScan):
    """A CScan (volume (U, V, W) uint8, voxel_size (3,) [m], truth: beams in air) and, for the
    retina, ``tissue``: the OctTruth of the beams below the ILM (None for the board)."""

    tissue: OctTruth | None = None


def render_calibration(scene: CalibScene, rng: np.random.Generator,
                       scanner: ScannerSpec | None = None) -> CalibCScan:
    """Image the scene in its current state (``scene.data``) with ``scanner`` (default: the
    scene's). Deterministic for a given rng state."""
    scanner = scene.scanner if scanner is None else scanner
    if scanner.zero_delay is None:
        raise OctError("scanner.zero_delay: expected a fixed window (every calibration volume "
                       "in one oct frame), got None")
    caster = embree_caster(scene.model, scene.data)
    origins, dirs = _rays(scanner)
    if scene.ilm_geom is None:
        dist, geom = caster.cast_group(VISIBLE_GROUPS, origins, dirs)
        tissue = None
    else:
        dist, geom, tissue = _retina_beams(caster, scene, scanner, origins, dirs)
    air = _truth(scanner, origins, dirs, np.zeros(len(origins)), 1.0, dist, geom)
    volume = _volume(scene, scanner, air, tissue, rng)
    return CalibCScan(volume, scanner.voxel_size, air, tissue)


@lru_cache(maxsize=2)
def _rays(scanner: ScannerSpec) -> tuple[np.ndarray, np.ndarray]:
    """The scanner's beams (read-only), computed once per scanner: every volume of an
    acquisition shares them."""
    rays = scanner.rays_world()
    for a in rays:
        a.setflags(write=False)
    return rays


def _truth(scanner: ScannerSpec, origin, direction, opl0, n_last, dist, geom) -> OctTruth:
    """OctTruth of beams (n_fast * n_slow, ...) row-major in (u, w)."""
    U, W = scanner.n_fast, scanner.n_slow
    return OctTruth(
        T_world_oct=scanner.T_world_scanner @ scanner.T_scanner_oct(scanner.zero_delay),
        T_world_scanner=scanner.T_world_scanner, voxel_size=scanner.voxel_size,
        zero_delay=float(scanner.zero_delay), pixel_opl=scanner.pixel_opl,
        origin=origin.reshape(U, W, 3), direction=direction.reshape(U, W, 3),
        opl0=opl0.reshape(U, W), n_last=float(n_last), dist=dist.reshape(U, W),
        geom=geom.reshape(U, W))


def _retina_beams(caster, scene: CalibScene, scanner: ScannerSpec, origins, dirs):
    """First surfaces in air (distances (N,), geom ids (N,)), the nearer of the ILM and any
    occluder (the needle), and the tissue OctTruth: every beam refracted at the ILM (whether or
    not the needle blocks it in air), cast on to the nearest of the needle and the RPE. The RPE
    lies under the ILM everywhere, so it is never a first surface in air."""
    n = scene.n_tissue
    t, normal = caster.cast_surface(scene.ilm_geom, origins, dirs, "smooth")
    t_occ, g_occ = caster.cast_group(OCCLUDERS, origins, dirs)
    occluded = np.nan_to_num(t_occ, nan=np.inf) < np.nan_to_num(t, nan=np.inf)
    first = np.where(occluded, t_occ, t)
    first_geom = np.where(occluded, g_occ, np.where(np.isfinite(t), scene.ilm_geom, -1))
    ok = np.flatnonzero(np.isfinite(t))
    o = np.full_like(origins, np.nan)
    d = np.full_like(dirs, np.nan)
    o[ok] = origins[ok] + t[ok, None] * dirs[ok]
    d[ok] = refract(dirs[ok], normal[ok], 1.0, n)[0]
    dist, geom = np.full(len(o), np.nan), np.full(len(o), -1, dtype=np.int32)
    if len(ok):
        t_needle, g_needle = caster.cast_group(GROUP_INSTRUMENTS, o[ok], d[ok])
        t_rpe, _ = caster.cast_surface(scene.rpe_geom, o[ok], d[ok], "smooth")
        needle = np.nan_to_num(t_needle, nan=np.inf) < np.nan_to_num(t_rpe, nan=np.inf)
        dist[ok] = np.where(needle, t_needle, t_rpe)
        geom[ok] = np.where(needle, g_needle, np.where(np.isfinite(t_rpe), scene.rpe_geom, -1))
    return first, first_geom.astype(np.int32), _truth(scanner, o, d, t, n, dist, geom)


def _volume(scene: CalibScene, scanner: ScannerSpec, air: OctTruth, tissue: OctTruth | None,
            rng: np.random.Generator) -> np.ndarray:
    """The (U, V, W) uint8 volume: first surfaces in air, then the needle under the ILM."""
    kinds = np.full(scene.model.ngeom, KIND_METAL)
    if scene.ilm_geom is not None:
        kinds[[scene.ilm_geom, scene.rpe_geom]] = KIND_TISSUE
    kind = np.where(air.geom >= 0, kinds[np.maximum(air.geom, 0)], 0)
    n_tissue = N_RETINA if scene.n_tissue is None else scene.n_tissue
    volume = fill(_pixels(air.surface_v), kind, scanner.n_depth, scanner.pixel_opl,
                  scanner.snr_db, scanner.speckle_looks, rng, n_tissue)
    if tissue is not None:
        _embed_needle(volume, scene, scanner, air, tissue, rng)
    return volume


def _embed_needle(volume, scene, scanner, air: OctTruth, tissue: OctTruth, rng) -> None:
    """Overwrite, in place, the A-scans that reach the needle under the ILM from its top
    pixel down with a metal profile (bright top, shadow)."""
    under = (air.geom == scene.ilm_geom) & np.isin(tissue.geom, scene.needle_geoms)
    px = _pixels(tissue.surface_v)
    under &= (px >= 0) & (px < scanner.n_depth)
    u, w = np.nonzero(under)
    if not len(u):
        return
    k0 = px[u, w]
    metal = fill(k0[:, None], np.full((len(u), 1), KIND_METAL), scanner.n_depth,
                 scanner.pixel_opl, scanner.snr_db, scanner.speckle_looks, rng)[:, :, 0]
    column = volume[u, :, w]                                            # (K, n_depth)
    below = np.arange(scanner.n_depth)[None, :] >= k0[:, None]
    volume[u, :, w] = np.where(below, metal, column)


def _pixels(v: np.ndarray) -> np.ndarray:
    """(U, W) int depth pixel of continuous depths v (NaN: -1, an empty A-scan)."""
    return np.where(np.isfinite(v), np.rint(np.nan_to_num(v, nan=-1.0)), -1).astype(int)


def image_at(scene: CalibScene, tip_world, rng: np.random.Generator,
             **servo_options) -> tuple[CalibCScan, ServoResult]:
    """Move the needle tip to ``tip_world`` (3,) [m] with seed 001's controller
    (``move_to``: stages only, from the current state), then image the scene.

    Returns (CalibCScan, ServoResult); the scene is left in the settled state."""
    result = move_to(scene, tip_world, rng, **servo_options)
    return render_calibration(scene, rng), result
