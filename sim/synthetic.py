"""Analytic registration pairs: an iiOCT cloud in the robot frame and a fan-scan OCT cloud in the
OCT display frame, made from an ``EyeSpec`` without MuJoCo — the foundation demo and the tests
of the registration core run on these.

Measurements and truth are kept apart: ``SyntheticPair.source`` / ``.target`` hold what a rig
would have (points, annotated landmarks and fiducials, each with annotation noise);
``.truth`` holds the exact values, for evaluation only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .eye import EyeSpec
from .frames import apply as _apply
from .oct.fan import PIVOT_DISTANCE, display_from_eye, eye_from_display_grid


@dataclass(frozen=True)
class Measured:
    """One modality as a rig sees it: points (N, 3), landmarks (2, 3) = fovea, ONH,
    fiducials (K, 3), all [m] in that modality's frame."""

    points: np.ndarray
    landmarks: np.ndarray
    fiducials: np.ndarray


@dataclass(frozen=True)
class PairTruth:
    """Exact values: T_world_eye (4, 4); fiducials, landmarks in the OCT frame and in the world
    (as (K, 3) / (2, 3) [m]); the true retina sphere (centre in world, radius)."""

    T_world_eye: np.ndarray
    fiducials_oct: np.ndarray
    fiducials_world: np.ndarray
    landmarks_oct: np.ndarray
    landmarks_world: np.ndarray
    sphere_center_world: np.ndarray
    radius: float


@dataclass(frozen=True)
class SyntheticPair:
    source: Measured       # OCT (z-up display frame)
    target: Measured       # iiOCT (robot/world frame)
    truth: PairTruth


@dataclass(frozen=True)
class PairSettings:
    """Sampling of the pair [m]: iiOCT grid spacing and noise, OCT A-scan grid over the field,
    OCT axial pixel, annotation noise, scanner pivot distance."""

    field: float = 10e-3
    iioct_spacing: float = 50e-6
    iioct_noise: float = 12.5e-6
    oct_grid: tuple[int, int] = (512, 128)
    oct_axial_pixel: float = 2.8e-6
    annotation_noise: float = 10e-6
    pivot_distance: float = PIVOT_DISTANCE


def random_pose(rng: np.random.Generator, tilt_deg: float = 3.0,
                offset: float = 0.05) -> np.ndarray:
    """A 4x4 pose: any rotation about z, a tilt up to ``tilt_deg``, a translation up to offset."""
    yaw = rng.uniform(-np.pi, np.pi)
    tilt_axis = np.append(rng.normal(size=2), 0.0)
    tilt = np.deg2rad(rng.uniform(0, tilt_deg)) * tilt_axis / np.linalg.norm(tilt_axis)
    T = np.eye(4)
    T[:3, :3] = (Rotation.from_rotvec(tilt) * Rotation.from_euler("z", yaw)).as_matrix()
    T[:3, 3] = rng.uniform(-offset, offset, size=3)
    return T


def make_pair(spec: EyeSpec, rng: np.random.Generator,
              settings: PairSettings = PairSettings()) -> SyntheticPair:
    """Sample an iiOCT/OCT pair of ``spec`` with a random eye pose in the robot frame."""
    T_world_eye = random_pose(rng)
    target, fid_world, lm_world = _iioct(spec, rng, settings, T_world_eye)
    source, fid_oct, lm_oct = _oct(spec, rng, settings)
    c_world = T_world_eye[:3, 3]
    truth = PairTruth(T_world_eye, fid_oct, fid_world, lm_oct, lm_world, c_world, spec.radius)
    return SyntheticPair(source, target, truth)


def _annotate(points: np.ndarray, rng: np.random.Generator, sigma: float) -> np.ndarray:
    return points + rng.normal(scale=sigma, size=points.shape)


def _iioct(spec, rng, s: PairSettings, T_world_eye):
    """Retina points of a square grid with radial Gaussian noise, in the world frame."""
    n = int(round(s.field / s.iioct_spacing)) + 1
    g = np.linspace(-s.field / 2, s.field / 2, n)
    xy = np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)
    p = spec.surface(xy)
    p += rng.normal(scale=s.iioct_noise, size=(len(p), 1)) * p / np.linalg.norm(p, axis=1,
                                                                                keepdims=True)
    fid = _apply(T_world_eye, spec.surface(np.asarray(spec.fiducials_xy)))
    lm = _apply(T_world_eye, spec.surface(spec.landmarks_xy()))
    measured = Measured(_apply(T_world_eye, p), _annotate(lm, rng, s.annotation_noise),
                        _annotate(fid, rng, s.annotation_noise))
    return measured, fid, lm


def _oct(spec, rng, s: PairSettings):
    """Fan-scan display of the A-scan grid, depth quantised to the axial pixel."""
    nu, nw = s.oct_grid
    XY = np.stack(np.meshgrid(np.linspace(-s.field / 2, s.field / 2, nu),
                              np.linspace(-s.field / 2, s.field / 2, nw), indexing="ij"),
                  axis=-1).reshape(-1, 2)
    _, disp = eye_from_display_grid(spec, XY, s.pivot_distance)
    disp[:, 2] = np.round(disp[:, 2] / s.oct_axial_pixel) * s.oct_axial_pixel
    fid = _display_of(spec, np.asarray(spec.fiducials_xy), s.pivot_distance)
    lm = _display_of(spec, spec.landmarks_xy(), s.pivot_distance)
    measured = Measured(disp, _annotate(lm, rng, s.annotation_noise),
                        _annotate(fid, rng, s.annotation_noise))
    return measured, fid, lm


def _display_of(spec, xy, pivot_distance):
    """Exact display coordinates of surface points at tangent coordinates xy."""
    return display_from_eye(spec.surface(xy), spec.radius, pivot_distance)
