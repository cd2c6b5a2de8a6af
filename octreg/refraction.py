"""Refraction dewarping of targets below a refracting surface (seed 001, section II-E).

An OCT measures optical path length (OPL) along each A-scan and displays it as distance by
dividing by one *display index* n_display, fixed by how the depth axis was calibrated. Seed 001
calibrates its pixels in air (n_display = 1.0): 3.6 um per pixel in air, which is 3.6 / 1.33 =
2.7 um of retina. It also draws every A-scan along the unrefracted beam direction. A target
below the retina surface (index n_above above it, n_below under it) therefore shows up

- along the wrong direction: the beam bends at the surface, theta_t = arcsin(n_above /
  n_below sin theta_i) (eq. 3 of seed 001), but the image keeps the incident direction;
- at the wrong depth: below the surface the display shows d_image = d_physical n_below /
  n_display, so d_physical = d_image n_display / n_below (eq. 4; air display: d_image / 1.33).

``dewarp`` undoes both for image points in the oct frame; ``local_surface`` gives the surface
point and normal under each target from segmented surface points (``octreg.cscan_surface``).
With parallel A-scans, as in the oct frame, the beam direction is +V: (0, 1, 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .errors import (
    DegenerateFitError,
    InvalidCloudError,
    TooFewPointsError,
    TotalInternalReflectionError,
)
from .validation import as_count, as_points, as_positive

OCT_BEAM = np.array([0.0, 1.0, 0.0])    # parallel A-scans of the oct frame point along +V


@dataclass(frozen=True)
class LocalSurface:
    """Local surface planes under N targets.

    points: (N, 3) [m] where each target's A-scan crosses its plane; normals: (N, 3) unit,
    facing the scanner (normal . beam < 0); rms: (N,) plane-fit residual RMS [m] of the
    neighbouring surface points (a large value: a rough or curved patch).
    """

    points: np.ndarray
    normals: np.ndarray
    rms: np.ndarray


def snell_angle(theta_i, n1: float, n2: float) -> np.ndarray:
    """Refraction angle theta_t [rad] for incidence angles theta_i [rad] (eq. 3 of seed 001).

    theta_i: scalar or array in [-pi/2, pi/2] from the surface normal; n1, n2: indices of the
    medium of incidence and of transmission. Raises TotalInternalReflectionError where
    n1 sin(theta_i) > n2.
    """
    n1, n2 = _index(n1, "n1"), _index(n2, "n2")
    try:
        theta = np.asarray(theta_i, dtype=np.float64)
    except (TypeError, ValueError):
        theta = np.full(1, np.nan)
    if not np.isfinite(theta).all() or (np.abs(theta) > np.pi / 2).any():
        raise InvalidCloudError(
            f"snell_angle: expected finite incidence angles in [-pi/2, pi/2] rad, got {theta_i!r}")
    s = n1 / n2 * np.sin(theta)
    if (np.abs(s) > 1.0).any():
        raise TotalInternalReflectionError(
            f"snell_angle: expected n1 sin(theta_i) <= n2, got n1 = {n1}, n2 = {n2} and "
            f"|theta_i| up to {np.abs(theta).max():.6g} rad (critical angle "
            f"{np.arcsin(n2 / n1):.6g} rad)")
    return np.arcsin(s)                                      # eq. 3


def refract(beam_dirs: np.ndarray, normals: np.ndarray, n1: float, n2: float) -> np.ndarray:
    """Snell's law in vector form: unit (N, 3) beams through unit (N, 3) normals of either sign.

    t = eta b + (eta c - sqrt(k)) m, m the normal facing the beam, c = -b.m, eta = n1 / n2,
    k = 1 - eta^2 (1 - c^2); raises TotalInternalReflectionError where k < 0.
    """
    c = -np.einsum("ij,ij->i", beam_dirs, normals)
    m = np.where((c < 0)[:, None], -normals, normals)
    c = np.abs(c)
    eta = n1 / n2
    k = 1.0 - eta * eta * (1.0 - c * c)
    if (k < 0).any():
        raise TotalInternalReflectionError(
            f"refract: expected every beam to enter the lower medium, got total internal "
            f"reflection for {int((k < 0).sum())} of {len(k)} beams (n1 = {n1}, n2 = {n2})")
    t = eta * beam_dirs + (eta * c - np.sqrt(k))[:, None] * m
    return t / np.linalg.norm(t, axis=1, keepdims=True)


def dewarp(points_oct, surface_points, surface_normals, beam_dirs, n_above: float,
           n_below: float, n_display: float) -> np.ndarray:
    """Physical positions (N, 3) [m] of targets picked at image points (N, 3) [m], oct frame.

    surface_points: (N, 3) or (3,) [m], a point of the local surface plane under each target;
    surface_normals: (N, 3) or (3,), any length and sign; beam_dirs: (N, 3) or (3,), the
    A-scan direction (away from the scanner; (0, 1, 0) for the oct frame). The A-scan through
    the image point enters the plane at S; the target is displayed at S + d_image b and lies at
    S + d_image n_display / n_below t, t the refracted direction (eqs. 3-4 of seed 001). Image
    points above the plane stay on the beam, their distance to S scaled by n_display / n_above
    (unchanged when the display index is the upper medium's, as in seed 001).
    """
    p = as_points(points_oct, "dewarp points_oct")
    n = len(p)
    s0 = _rows(surface_points, n, "surface_points")
    normal = _unit(_rows(surface_normals, n, "surface_normals"), "surface_normals")
    b = _unit(_rows(beam_dirs, n, "beam_dirs"), "beam_dirs")
    n_above, n_below = _index(n_above, "n_above"), _index(n_below, "n_below")
    n_display = _index(n_display, "n_display")
    bn = np.einsum("ij,ij->i", b, normal)
    if (np.abs(bn) < 1e-12).any():
        raise DegenerateFitError(
            "dewarp: expected beams that cross the surface, got beams parallel to it")
    d_image = np.einsum("ij,ij->i", p - s0, normal) / bn     # along b, from S to the image point
    entry = p - d_image[:, None] * b
    below = d_image > 0
    out = entry + (d_image * n_display / n_above)[:, None] * b
    if below.any():
        t = refract(b[below], normal[below], n_above, n_below)           # eq. 3
        d_phys = d_image[below] * n_display / n_below                    # eq. 4
        out[below] = entry[below] + d_phys[:, None] * t
    return out


def local_surface(surface_points, targets, beam_dir=OCT_BEAM, k: int = 16) -> LocalSurface:
    """Plane fits of the segmented surface under each target, for ``dewarp``.

    surface_points: (K, 3) [m] in the oct frame (e.g. ``cscan_surface``); targets: (N, 3) [m];
    beam_dir: (3,), the A-scan direction. For every target, the k surface points nearest to it
    across the beam (in the plane normal to beam_dir) are fitted with a plane (SVD); its point
    on the target's A-scan and its normal are returned.
    """
    surf = as_points(surface_points, "local_surface surface_points", min_points=3)
    tgt = as_points(targets, "local_surface targets")
    b = _unit(_rows(beam_dir, 1, "beam_dir"), "beam_dir")[0]
    k = as_count(k, "local_surface k", 3)
    if len(surf) < k:
        raise TooFewPointsError(
            f"local_surface: expected at least k = {k} surface points, got {len(surf)}")
    basis = _across(b)
    _, idx = cKDTree(surf @ basis.T).query(tgt @ basis.T, k=k)
    planes = [_fit_plane(surf[i], b) for i in idx]
    normals = np.array([pl[1] for pl in planes])
    centers = np.array([pl[0] for pl in planes])
    d = np.einsum("ij,ij->i", tgt - centers, normals) / (normals @ b)
    return LocalSurface(points=tgt - d[:, None] * b, normals=normals,
                        rms=np.array([pl[2] for pl in planes]))


def _fit_plane(q: np.ndarray, beam: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane (centroid, unit normal facing the scanner, residual RMS) of (k, 3)."""
    c = q.mean(axis=0)
    _, s, vt = np.linalg.svd(q - c, full_matrices=False)
    if s[1] <= 1e-9 * s[0]:
        raise DegenerateFitError(
            f"local_surface: expected surface points spanning a plane, got {len(q)} collinear "
            f"neighbours near {c}")
    normal = vt[2] if vt[2] @ beam < 0 else -vt[2]
    if abs(normal @ beam) < 1e-6:
        raise DegenerateFitError(
            f"local_surface: expected a surface crossed by the beam, got a plane parallel to "
            f"it near {c}")
    return c, normal, float(s[2] / np.sqrt(len(q)))


def _across(b: np.ndarray) -> np.ndarray:
    """(2, 3) orthonormal basis of the plane normal to unit b."""
    helper = np.eye(3)[np.argmin(np.abs(b))]
    e1 = np.cross(b, helper)
    e1 /= np.linalg.norm(e1)
    return np.array([e1, np.cross(b, e1)])


def _rows(value, n: int, name: str) -> np.ndarray:
    """(3,) or (n, 3) finite array broadcast to (n, 3)."""
    expected = f"{name}: expected a finite (3,) or ({n}, 3) array"
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidCloudError(f"{expected}, got {value!r:.200}") from None
    if arr.shape not in ((3,), (n, 3)) or not np.isfinite(arr).all():
        raise InvalidCloudError(f"{expected}, got shape {arr.shape}")
    return np.broadcast_to(arr, (n, 3))


def _unit(v: np.ndarray, name: str) -> np.ndarray:
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    if (norm == 0).any():
        raise InvalidCloudError(f"{name}: expected non-zero vectors, got a zero row")
    return v / norm


def _index(n, name: str) -> float:
    return as_positive(n, name, "a finite refractive index > 0")
