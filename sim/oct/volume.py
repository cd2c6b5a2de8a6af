"""Intensities of a C-scan: a layered retina or a bright metal top with its shadow below the
first surface of every A-scan, speckle and a noise floor, log-compressed to uint8.

Reflectivity profiles are tabulated in depth pixels below the surface pixel. Tissue layers are
placed by physical depth below the ILM (OPL / ``N_RETINA``): bright ILM/NFL, darker
ganglion/plexiform/nuclear layers, the bright ellipsoid zone and RPE about 250 um below the
ILM, then choroid and sclera fading into the floor. Metal (wires, instruments) reflects a thin
bright band at its top and shadows everything below.

Noise, per voxel: x = r s + n with multiplicative speckle s ~ Gamma(looks, 1 / looks) and an
additive floor n ~ Exp(mean 10^(-snr/10)) relative to the ILM reflectivity (r = 1); displayed
as 255 (10 log10 x - LO) / (HI - LO). It is sampled by inverse CDF over 256 equiprobable
strata (one random byte per voxel from the Generator's bit stream indexes a per-level table),
which is fast and bounds the tails at the 1/512 quantiles: with the default noise no floor
voxel reaches ``SURFACE_THRESHOLD`` and no surface voxel falls below it.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy import stats

SURFACE_THRESHOLD = 128          # uint8: first bright pixel = surface (octreg.cscan_surface)
N_RETINA = 1.38                  # group index of retinal tissue
DISPLAY_DB = (-50.0, 5.0)        # [dB re ILM] mapped to 0 .. 255
KIND_EMPTY, KIND_TISSUE, KIND_METAL = 0, 1, 2
N_LEVELS = 64                    # level 0: no signal; 1 .. 63: DISPLAY_DB in equal dB steps
_STRATA = 256
_GRID = 128                      # quantiles per noise term when building the table
_CHUNK = 8                       # U slabs filled at a time (bounded temporaries)

# (top, bottom) [m] below the ILM and reflectivity [dB re ILM]
TISSUE_LAYERS = ((0.0, 15e-6, 0.0), (15e-6, 50e-6, -3.0), (50e-6, 90e-6, -14.0),
                 (90e-6, 125e-6, -9.0), (125e-6, 155e-6, -18.0), (155e-6, 180e-6, -10.0),
                 (180e-6, 232e-6, -20.0), (232e-6, 242e-6, -6.0), (242e-6, 270e-6, 0.0))
CHOROID_DB, CHOROID_FADE = -10.0, 0.1e6      # [dB] below the RPE, fading [dB/m]
METAL_BAND, METAL_DB = 10e-6, 3.0             # [m of OPL] bright top of metal, [dB]


def level_of(db: np.ndarray) -> np.ndarray:
    """Level index (uint16) of reflectivities [dB re ILM]; <= DISPLAY_DB[0] -> 0 (no signal)."""
    lo, hi = DISPLAY_DB
    lev = 1 + np.rint((np.asarray(db, dtype=float) - lo) / (hi - lo) * (N_LEVELS - 2))
    return np.where(np.asarray(db) > lo, np.clip(lev, 1, N_LEVELS - 1), 0).astype(np.uint16)


def tissue_db(depth: np.ndarray) -> np.ndarray:
    """Reflectivity [dB] at physical depths (K,) [m] below the ILM."""
    db = CHOROID_DB - CHOROID_FADE * (depth - TISSUE_LAYERS[-1][1])
    for top, bottom, value in TISSUE_LAYERS:
        db = np.where((depth >= top) & (depth < bottom), value, db)
    return db


def profiles(n_depth: int, pixel_opl: float, n_tissue: float = N_RETINA) -> np.ndarray:
    """(3, n_depth) levels below the surface pixel for KIND_EMPTY, _TISSUE, _METAL; tissue
    depth is OPL / n_tissue."""
    opl = np.arange(n_depth) * pixel_opl
    metal = np.where(opl < METAL_BAND, METAL_DB, -np.inf)
    return np.stack([np.zeros(n_depth, dtype=np.uint16), level_of(tissue_db(opl / n_tissue)),
                     level_of(metal)])


@lru_cache(maxsize=8)
def noise_table(snr_db: float, looks: float) -> np.ndarray:
    """(N_LEVELS, 256) uint8: displayed value of stratum b of x = r s + n at each level."""
    p = (np.arange(_GRID) + 0.5) / _GRID
    s = np.ones(1) if np.isinf(looks) else stats.gamma.ppf(p, looks, scale=1.0 / looks)
    n = np.zeros(1) if np.isinf(snr_db) else stats.expon.ppf(p) * 10 ** (-snr_db / 10)
    lo, hi = DISPLAY_DB
    db = lo + np.arange(N_LEVELS - 1) * (hi - lo) / (N_LEVELS - 2)
    r = np.concatenate([[0.0], 10 ** (db / 10)])
    x = r[:, None, None] * s[None, :, None] + n[None, None, :]
    x = np.sort(x.reshape(N_LEVELS, -1), axis=1)
    pick = ((np.arange(_STRATA) + 0.5) * x.shape[1] / _STRATA).astype(int)
    with np.errstate(divide="ignore"):
        shown = 255.0 * (10 * np.log10(x[:, pick]) - lo) / (hi - lo)
    table = np.clip(np.rint(shown), 0, 255).astype(np.uint8)
    table.setflags(write=False)
    return table


def fill(surface_px: np.ndarray, kind: np.ndarray, n_depth: int, pixel_opl: float,
         snr_db: float, looks: float, rng: np.random.Generator,
         n_tissue: float = N_RETINA) -> np.ndarray:
    """The (U, n_depth, W) uint8 volume.

    surface_px: (U, W) int, depth pixel of the first surface (outside [0, n_depth): empty
    A-scan); kind: (U, W) KIND_*; pixel_opl: OPL of one pixel [m]; n_tissue: group index that
    turns OPL below a tissue surface into physical depth for the layers.
    """
    U, W = surface_px.shape
    inside = (surface_px >= 0) & (surface_px < n_depth)
    kind = np.where(inside, kind, KIND_EMPTY)
    k0 = np.where(inside, surface_px, 0)
    prof = profiles(n_depth, pixel_opl, n_tissue)
    lengths = [int(np.flatnonzero(p)[-1]) + 1 if p.any() else 0 for p in prof]
    table = noise_table(float(snr_db), float(looks))
    out = np.empty((U, n_depth, W), dtype=np.uint8)
    floor = _pair_table(float(snr_db), float(looks))
    pad = n_depth + max(lengths) + 1              # a stretch may run past the window bottom
    pad += pad % 2                                # rows of whole byte pairs
    noise, values = np.zeros((_CHUNK * W, pad), np.uint8), np.empty((_CHUNK * W, pad), np.uint8)
    for u0 in range(0, U, _CHUNK):
        u1 = min(U, u0 + _CHUNK)
        A = (u1 - u0) * W
        noise[:A, :n_depth] = _random_bytes(rng, (u1 - u0, W, n_depth)).reshape(A, n_depth)
        # level 0 (no signal) everywhere, two voxels per lookup; then the reflecting stretch
        np.take(floor, noise[:A].view(np.uint16), out=values[:A].view(np.uint16))
        for k in (KIND_TISSUE, KIND_METAL):            # under each surface
            ascans = np.flatnonzero(kind[u0:u1].ravel() == k)
            if len(ascans) and lengths[k]:
                _reflections(values[:A], noise[:A], prof[k, :lengths[k]], table, ascans,
                             k0[u0:u1].ravel()[ascans])
        out[u0:u1] = values[:A, :n_depth].reshape(u1 - u0, W, n_depth).transpose(0, 2, 1)
    return out


@lru_cache(maxsize=8)
def _pair_table(snr_db: float, looks: float) -> np.ndarray:
    """(65536,) uint16: level-0 values of two noise bytes at once (native byte order)."""
    level0 = noise_table(snr_db, looks)[0]
    pairs = np.arange(65536, dtype=np.uint16).view(np.uint8).reshape(-1, 2)
    table = level0[pairs].copy().view(np.uint16).ravel()
    table.setflags(write=False)
    return table


def _reflections(values, noise, levels, table, ascans, k0) -> None:
    """Overwrite, in place, rows ``ascans`` (K,) of values (A, n_depth + pad) uint8 from their
    surface pixels k0 (K,) on with ``levels`` (L,) and the noise bytes of the same voxels."""
    L = len(levels)
    windows = sliding_window_view(noise, L, axis=1)[ascans, k0]           # (K, L)
    shown = table.ravel()[(levels.astype(np.intp) << 8) | windows]
    sliding_window_view(values, L, axis=1, writeable=True)[ascans, k0] = shown


def _random_bytes(rng: np.random.Generator, shape) -> np.ndarray:
    """Uniform bytes of ``shape`` from the Generator's bit stream (raw 64-bit words, 5x faster
    than ``rng.integers``); reproducible for a seed on one machine (byte order)."""
    n = int(np.prod(shape))
    words = rng.bit_generator.random_raw(-(-n // 8))
    return words.view(np.uint8)[:n].reshape(shape)


def threshold_margins(snr_db: float, looks: float) -> tuple[int, int]:
    """(brightest floor voxel, darkest ILM voxel) the noise can produce, uint8."""
    table = noise_table(float(snr_db), float(looks))
    return int(table[0].max()), int(table[int(level_of(0.0))].min())
