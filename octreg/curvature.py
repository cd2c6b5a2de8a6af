"""Curvature correction, eq. 3 of seed 000.

The OCT display lays fan-scanned A-scans side by side, which flattens the retina. The iiOCT
sphere (true radius) is placed tangent to the OCT sphere at the fovea — its centre on the line
fovea -> OCT centre, so both spheres touch at the foot of the fovea on the OCT sphere. For every
OCT point p a line runs from p to the OCT sphere centre c; it meets the lower hemispheres of
both spheres at j_oct and j_iioct, and p is moved by eps = j_iioct - j_oct. The field depends
only on the direction from c, so it deforms the cloud and keeps its features (the foveal pit,
the ONH cup): points are not projected onto a sphere.

"Lower" hemisphere: the retina is a bowl that opens toward its centre, so the lower half is the
one on the far side of the centre from the pupil, i.e. (j - centre)·u < 0 with u the unit
vector fovea -> OCT centre.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidCloudError, OctregError, RegistrationFailedError
from .sphere import Sphere, as_sphere
from .validation import as_points, as_positive, as_vector3


def target_sphere_center(sphere_src: Sphere, target_radius: float, fovea) -> np.ndarray:
    """Centre (3,) [m] of the target sphere of ``target_radius`` [m] tangent to ``sphere_src``
    at the (3,) ``fovea`` [m]."""
    sphere_src = as_sphere(sphere_src, "sphere_src")
    target_radius = as_positive(target_radius, "target_radius", "a positive radius [m]")
    u = _axis(sphere_src, as_vector3(fovea, "fovea"))
    foot = sphere_src.center - sphere_src.radius * u     # touching point of both spheres
    return foot + target_radius * u


def correct_curvature(points, sphere_src: Sphere, target_radius: float, fovea) -> np.ndarray:
    """Deform (N, 3) OCT points [m] so that ``sphere_src`` becomes a sphere of ``target_radius``.

    Eq. 3: p* = p + (j_iioct - j_oct). Returns an (N, 3) array in the same frame.
    Raises RegistrationFailedError when a line p -> centre misses the target sphere.
    """
    p = as_points(points, "correct_curvature points")
    sphere_src = as_sphere(sphere_src, "sphere_src")
    target_radius = as_positive(target_radius, "target_radius", "a positive radius [m]")
    fovea = as_vector3(fovea, "fovea")
    c_src = sphere_src.center
    c_tgt = target_sphere_center(sphere_src, target_radius, fovea)
    u = _axis(sphere_src, fovea)
    d = c_src - p
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not (norm > 0).all():
        raise InvalidCloudError(
            f"correct_curvature: expected points away from the OCT sphere centre {c_src} [m] "
            f"(the line to it has no direction), got {int((norm == 0).sum())} at it (first "
            f"at row {int(np.flatnonzero(norm == 0)[0])})")
    d /= norm                                              # line direction, toward c_src
    j_src = c_src - sphere_src.radius * d                  # lower-hemisphere hit on S_oct
    j_tgt = _lower_intersection(c_src, d, c_tgt, target_radius, u)
    return p + (j_tgt - j_src)                             # eq. 3


def _axis(sphere_src: Sphere, fovea: np.ndarray) -> np.ndarray:
    """Unit vector from the fovea to the OCT sphere centre."""
    u = sphere_src.center - fovea
    norm = np.linalg.norm(u)
    if norm == 0:
        raise OctregError("fovea coincides with the sphere centre: expected a point on the retina")
    return u / norm


def _lower_intersection(origin, d, center, radius, u) -> np.ndarray:
    """Intersections of lines origin + t d with the sphere's lower hemisphere, (N, 3)."""
    oc = origin - center                                   # the same for every line
    b = d @ oc
    disc = b * b - (oc @ oc - radius * radius)
    if (disc < 0).any():
        n = int((disc < 0).sum())
        raise RegistrationFailedError(
            f"correct_curvature: {n} lines toward the OCT centre miss the target sphere of "
            f"radius {radius:.4g} m; expected a cloud within the correctable field")
    root = np.sqrt(disc)
    t = np.stack([-b - root, -b + root], axis=1)
    hits = origin + t[..., None] * d[:, None, :]           # (N, 2, 3)
    height = (hits - center) @ u                           # < 0 on the lower hemisphere
    pick = np.argmin(height, axis=1)
    return hits[np.arange(len(d)), pick]
