"""Closed-form fan-scan OCT display of an analytic eye (no refraction), the flattening seed 000
corrects.

A scanner pivot sits on the visual axis at ``pivot_distance`` in front of the fovea. Each A-scan
leaves the pivot at scan angles (theta_x, theta_y), direction unit(tan theta_x, tan theta_y, -1)
in the eye frame, and meets the retina at path length l. The device lays the A-scans side by
side: display coordinates X = L theta_x, Y = L theta_y (scan field calibrated at the fovea
depth, L = pivot_distance) and Z = L - l (height above the fovea, +z toward the scanner). For a
sphere of radius R whose centre lies h = L - R behind the pivot, the displayed surface has a
small-angle radius R (R + h) / h.

This is the analytic reference for the ray-cast OCT of ``sim.oct``; clouds it makes are used by
the foundation demo and tests.
"""

from __future__ import annotations

import numpy as np

from ..eye import EyeSpec
from .spec import SCANNER_PIVOT_DISTANCE

# Pivot to fovea: the ray-cast scanner's one value for both eyes (sim.oct.spec; why 17.8 mm
# rather than the small-angle estimate: docs/notes.md#oct-scanner-pivot).
PIVOT_DISTANCE = SCANNER_PIVOT_DISTANCE


def pivot_position(radius: float, pivot_distance: float = PIVOT_DISTANCE) -> np.ndarray:
    """Scanner pivot (3,) [m] in the eye frame: on the visual axis, pivot_distance above the
    fovea of the sphere of ``radius``."""
    return np.array([0.0, 0.0, pivot_distance - radius])


def display_from_eye(points_eye: np.ndarray, radius: float,
                     pivot_distance: float = PIVOT_DISTANCE) -> np.ndarray:
    """Map eye-frame points (N, 3) [m] of an eye of sphere ``radius`` to display coords (N, 3)."""
    p = np.asarray(points_eye, dtype=float)
    q = p - pivot_position(radius, pivot_distance)
    theta = np.arctan2(q[:, :2], -q[:, 2:3])
    return np.column_stack([pivot_distance * theta,
                            pivot_distance - np.linalg.norm(q, axis=1)])


def eye_from_display_grid(spec: EyeSpec, XY: np.ndarray,
                          pivot_distance: float = PIVOT_DISTANCE, iterations: int = 8):
    """Trace the A-scans of display positions XY (N, 2) [m] onto the retina of ``spec``.

    Returns (points_eye (N, 3), display (N, 3)). Each ray is intersected with the sphere of
    radius R(direction) - h, h the feature height where it lands, iterated to a fixed point.
    """
    XY = np.asarray(XY, dtype=float)
    pivot = pivot_position(spec.radius, pivot_distance)
    d = np.column_stack([np.tan(XY / pivot_distance), -np.ones(len(XY))])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = np.full(len(XY), spec.radius)
    for _ in range(iterations):
        p = pivot + _far_hit(pivot, d, r)[:, None] * d
        xy = -spec.radius * p[:, :2] / p[:, 2:3]                   # gnomonic (x, y)
        r = spec.base_radius(spec.directions(xy)) - spec.height(xy)
    p = pivot + _far_hit(pivot, d, r)[:, None] * d
    return p, display_from_eye(p, spec.radius, pivot_distance)


def _far_hit(origin: np.ndarray, d: np.ndarray, radius: np.ndarray) -> np.ndarray:
    """Path length to the far intersection of rays origin + t d with origin-centred spheres."""
    b = d @ origin
    return -b + np.sqrt(b * b - (origin @ origin - radius * radius))

