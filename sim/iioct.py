"""Instrument-integrated OCT (iiOCT): one A-scan fibre in the tool tip, looking along +z of the
tip frame (seed 000: 12.8 mm working distance, 1024 px of 12.5 µm, 50 Hz).

Each sample casts one ``mj_ray`` from the tip along the beam against the retina group (the
instrument sits in another geom group, so it never occludes itself). The fibre does not report
a distance: it returns an A-scan intensity profile (the retinal layers below the first surface,
an additive noise floor), which ``octreg.mscan_distances`` segments like any M-scan. Signal
strength falls with distance (the working-distance roll-off) and with the incidence angle;
where the surface peak no longer reaches the segmentation threshold the A-scan is empty — a
dropout (``detection_amplitude`` is the relative amplitude that just meets the threshold).

The device divides the optical path by the index of the medium it is calibrated for
(``assumed_index``), so a medium of another index scales the measured distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from .errors import ConfigurationError
from .eye_model import GROUP_RETINA

# retinal reflectivity below the first surface: (depth from [m], to [m], level, decay length [m])
RETINA_LAYERS = ((0.0, 20e-6, 1.0, np.inf), (20e-6, 200e-6, 0.6, 120e-6),
                 (200e-6, 240e-6, 0.15, np.inf), (240e-6, 270e-6, 0.7, np.inf),
                 (270e-6, 600e-6, 0.3, 150e-6))


def _check_spec(s: IioctSpec) -> None:
    """Raise ConfigurationError naming the first setting the fibre cannot have."""
    checks = (("n_pixels", isinstance(s.n_pixels, (int, np.integer)) and s.n_pixels >= 1,
               "an integer >= 1"),
              ("pixel_size", s.pixel_size > 0, "> 0 m"), ("rate_hz", s.rate_hz > 0, "> 0 Hz"),
              ("distance_noise", s.distance_noise >= 0, ">= 0 m"),
              ("medium_index", s.medium_index >= 1, "a refractive index >= 1"),
              ("assumed_index", s.assumed_index >= 1, "a refractive index >= 1"),
              ("rolloff_distance", s.rolloff_distance > 0, "> 0 m"),
              ("incidence_exponent", s.incidence_exponent >= 0, ">= 0"),
              ("detection_amplitude", 0 < s.detection_amplitude <= 1, "in (0, 1]"),
              ("noise_floor", s.noise_floor >= 0, ">= 0"),
              ("threshold", 0 < s.threshold <= 255, "a uint8 level in (0, 255]"))
    for name, ok, expected in checks:
        if not ok:
            raise ConfigurationError(f"{name}: expected {expected}, got {getattr(s, name)!r}")


@dataclass(frozen=True)
class IioctSpec:
    """The iiOCT fibre [SI]: depth range = n_pixels * pixel_size."""

    n_pixels: int = 1024
    pixel_size: float = 12.5e-6
    rate_hz: float = 50.0
    distance_noise: float = 5e-6          # [m] Gaussian, before pixel quantisation
    medium_index: float = 1.336           # index the beam travels in (vitreous; 1.0 open-sky)
    assumed_index: float = 1.336          # index the device is calibrated for
    rolloff_distance: float = 12e-3       # [m] amplitude exp(-(d / L)^2)
    incidence_exponent: float = 1.0       # amplitude cos(theta)^k (diffuse-ish retina)
    detection_amplitude: float = 0.3      # relative surface amplitude that meets the threshold
    noise_floor: float = 0.01             # additive Gaussian noise, relative amplitude
    threshold: int = 128                  # segmentation threshold of the uint8 M-scan

    def __post_init__(self):
        _check_spec(self)

    @property
    def working_distance(self) -> float:
        return self.n_pixels * self.pixel_size


@dataclass(frozen=True)
class IioctTruth:
    """Exact values per sample (evaluation only): distance [m] (NaN: no surface within range),
    hit points (T, 3) [m], incidence cosines (T,), geom ids (T,)."""

    distance: np.ndarray
    points: np.ndarray
    cos_incidence: np.ndarray
    geom: np.ndarray


@dataclass(frozen=True)
class MScan:
    """What the rig records: the (T, n_pixels) uint8 M-scan; truth kept apart."""

    mscan: np.ndarray
    spec: IioctSpec
    truth: IioctTruth


def cast(model: mujoco.MjModel, data: mujoco.MjData, origins: np.ndarray,
         directions: np.ndarray, max_distance: float,
         group: int = GROUP_RETINA) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """First hits of rays (T, 3) from ``origins`` along unit ``directions`` on one geom group.

    Returns distance (T,) [m] (NaN beyond max_distance or no hit), unit normals (T, 3), geom
    ids (T,) (-1 where none). Static geoms are included (the eye is static).
    """
    groups = np.zeros(6, np.uint8)
    groups[group] = 1
    n = len(origins)
    dist, normals, geoms = np.full(n, np.nan), np.zeros((n, 3)), np.full(n, -1, np.int32)
    gid, nrm = np.zeros(1, np.int32), np.zeros(3)
    for i in range(n):
        d = mujoco.mj_ray(model, data, origins[i], directions[i], groups, 1, -1, gid, nrm)
        if 0 <= d <= max_distance:
            dist[i], normals[i], geoms[i] = d, nrm, gid[0]
    return dist, normals, geoms


def record_mscan(model: mujoco.MjModel, data: mujoco.MjData, tip_positions: np.ndarray,
                 tip_directions: np.ndarray, rng: np.random.Generator,
                 spec: IioctSpec = IioctSpec()) -> MScan:
    """Cast the fibre from T tip poses, positions (T, 3) [m] and beam directions (T, 3) (world
    frame), and render their (T, n_pixels) uint8 M-scan; ``rng`` draws the noise."""
    pos, direc = _check_poses(tip_positions, tip_directions)
    optical_range = spec.working_distance * spec.assumed_index / spec.medium_index
    dist, normals, geoms = cast(model, data, pos, direc, optical_range)
    cos_inc = np.abs(np.einsum("ij,ij->i", normals, direc))
    truth = IioctTruth(dist, pos + np.nan_to_num(dist)[:, None] * direc, cos_inc, geoms)
    return MScan(render_mscan(dist, cos_inc, rng, spec), spec, truth)


def render_mscan(distance: np.ndarray, cos_incidence: np.ndarray, rng: np.random.Generator,
                 spec: IioctSpec = IioctSpec()) -> np.ndarray:
    """(T, n_pixels) uint8 A-scans for true distances (T,) [m] (NaN: nothing in range)."""
    measured = distance * spec.medium_index / spec.assumed_index
    measured = measured + rng.normal(scale=spec.distance_noise, size=len(distance))
    amplitude = (np.exp(-(measured / spec.rolloff_distance) ** 2)
                 * cos_incidence ** spec.incidence_exponent)
    amplitude = np.where(np.isfinite(measured), amplitude, 0.0)
    gain = spec.threshold / spec.detection_amplitude           # strong surfaces saturate
    noise = rng.standard_normal((len(distance), spec.n_pixels), dtype=np.float32)
    signal = noise * np.float32(spec.noise_floor * gain)
    _add_layers(signal, np.nan_to_num(measured, nan=-1.0), amplitude * gain, spec.pixel_size)
    return np.clip(np.rint(signal), 0, 255).astype(np.uint8)


def _add_layers(signal: np.ndarray, measured: np.ndarray, peak: np.ndarray, pixel: float) -> None:
    """Add the layer profile below each surface into ``signal`` (T, n), in place.

    Pixel k covers [k - 1/2, k + 1/2) pixels of distance, so its far edge meets the surface
    first; only the pixels the layers reach (RETINA_LAYERS' depth) are touched.
    """
    n = signal.shape[1]
    reach = int(np.ceil(RETINA_LAYERS[-1][1] / pixel)) + 1
    first = np.ceil(measured / pixel - 0.5).astype(int)                   # (T,)
    cols = first[:, None] + np.arange(reach)[None, :]                      # (T, reach)
    depth = (cols + 0.5) * pixel - measured[:, None]
    value = peak[:, None] * _layer_profile(depth)
    inside = (cols >= 0) & (cols < n) & (measured[:, None] >= 0)
    rows = np.broadcast_to(np.arange(len(measured))[:, None], cols.shape)
    signal[rows[inside], cols[inside]] += value[inside].astype(signal.dtype)


def _layer_profile(depth: np.ndarray) -> np.ndarray:
    """Relative reflectivity at depth below the first surface (negative: the vitreous, 0)."""
    out = np.zeros_like(depth)
    for start, stop, level, decay in RETINA_LAYERS:
        inside = (depth >= start) & (depth < stop)
        out[inside] = level * np.exp(-(depth[inside] - start) / decay)
    return out


def _check_poses(positions, directions) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(positions, dtype=float)
    direc = np.asarray(directions, dtype=float)
    if pos.ndim != 2 or pos.shape[1] != 3 or direc.shape != pos.shape:
        raise ConfigurationError(f"iiOCT: expected positions and directions of shape (T, 3), "
                                 f"got {pos.shape} and {direc.shape}")
    norm = np.linalg.norm(direc, axis=1, keepdims=True)
    if not (np.isfinite(pos).all() and np.isfinite(direc).all() and (norm > 0).all()):
        raise ConfigurationError("iiOCT: expected finite positions and non-zero finite "
                                 "directions")
    return pos, direc / norm
