"""Ellipsoidal curvature correction: eq. 3 of seed 000 with its two spheres made ellipsoids.

Seed 000 suggests refining its curvature correction (CC) "by employing alternative fitting
methods, such as ellipsoidal fitting". As in eq. 3, every OCT point p moves along the line
p -> c_src (the centre of the source ellipsoid, fitted to the OCT cloud) by eps = j_tgt - j_src,
the line's hits on the retina-side halves of the source ellipsoid and of the target ellipsoid
placed tangent to it at the OCT fovea. The field depends only on the direction from c_src, so
it deforms the cloud and keeps its features; landmarks and fiducials go through the same map
(``EllipsoidMap``).

Placing the target. Its shape comes from the iiOCT cloud, in the robot frame, whose rotation
against the OCT frame is unknown before the alignment — a sphere needs none, an ellipsoid
needs its principal directions. Both clouds share the landmarks, so each gets a landmark frame
(``landmark_frame``): origin at the foot of the fovea on its ellipsoid (the radial projection
toward the centre, as the foot c - r u of eq. 3), z the inward surface normal there (toward
the centre), x toward the ONH projected on the tangent plane. The target is carried from the
iiOCT landmark frame into the OCT one: it then touches the source at the foot with the same
normal, and its principal directions keep their angles to the fovea -> ONH direction. With
spheres this is ``correct_curvature`` exactly (a sphere ignores the azimuth).

Retina side: of a line's two hits on the target, the one lower along the normal n at the foot,
as the lower hemisphere of ``correct_curvature``; on the source, the hit on p's side of c_src.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .ellipsoid import Ellipsoid, as_ellipsoid
from .errors import InvalidCloudError, MissingLandmarkError, RegistrationFailedError
from .landmarks import Landmarks
from .validation import as_points


@dataclass(frozen=True)
class EllipsoidMap:
    """The ellipsoidal eq. 3 deformation as applied, all in the OCT frame: ``source`` (fitted
    to the OCT cloud), ``target`` (the iiOCT ellipsoid placed tangent at the OCT fovea),
    ``normal`` (3,) the inward unit normal at the touching point (selects the retina side),
    ``origin`` (3,) the point the lines of eq. 3 run to (None: the source centre). Call it
    on (N, 3) points [m] (cloud, landmarks, fiducials) to get them corrected."""

    source: Ellipsoid
    target: Ellipsoid
    normal: np.ndarray
    origin: np.ndarray | None = None

    def __call__(self, points) -> np.ndarray:
        return _corrected(as_points(points, "EllipsoidMap points"), self)


def ellipsoid_correction(points, ell_src: Ellipsoid, ell_tgt: Ellipsoid,
                         landmarks_src: Landmarks, landmarks_tgt: Landmarks) -> np.ndarray:
    """Deform (N, 3) OCT points [m] so that ``ell_src`` (OCT frame) becomes the shape of
    ``ell_tgt`` (iiOCT frame), tangent at the OCT fovea; landmarks in each cloud's own frame.
    Returns (N, 3) [m] in the OCT frame. RegistrationFailedError when a line misses the target.
    """
    return ellipsoid_map(ell_src, ell_tgt, landmarks_src, landmarks_tgt)(points)


def ellipsoid_map(ell_src: Ellipsoid, ell_tgt: Ellipsoid, landmarks_src: Landmarks,
                  landmarks_tgt: Landmarks, origin_src=None, origin_tgt=None) -> EllipsoidMap:
    """The ``EllipsoidMap`` of ``ellipsoid_correction`` (same arguments, no points).
    origin_src, origin_tgt: (3,) [m] the points the lines run to in each cloud (None: each
    ellipsoid's centre). The pipeline passes the fitted spheres' centres: on the flattened
    display the ellipsoid's axis along the cap, hence its centre, is barely determined
    (``octreg.ellipsoid``), and lines toward a far centre would shift the cloud laterally;
    the sphere's centre is where eq. 3 runs them, so a spherical eye is corrected as by eq. 3."""
    ell_src = as_ellipsoid(ell_src, "ell_src")
    ell_tgt = as_ellipsoid(ell_tgt, "ell_tgt")
    T_src = landmark_frame(ell_src, landmarks_src, "landmarks_src", origin_src)
    T_tgt = landmark_frame(ell_tgt, landmarks_tgt, "landmarks_tgt", origin_tgt)
    T = T_src @ np.linalg.inv(T_tgt)                   # iiOCT frame -> OCT frame
    placed = replace(ell_tgt, center=T[:3, :3] @ ell_tgt.center + T[:3, 3],
                     rotation=T[:3, :3] @ ell_tgt.rotation)
    origin = None if origin_src is None else np.asarray(origin_src, dtype=float).copy()
    return EllipsoidMap(ell_src, placed, T_src[:3, 2].copy(), origin)


def landmark_frame(ell: Ellipsoid, landmarks: Landmarks, name: str = "landmarks",
                   origin=None) -> np.ndarray:
    """(4, 4) T_cloud_landmark: origin at the fovea's foot on ``ell`` (along the line from
    ``origin``, default the centre), z the inward normal there, x toward the ONH in the
    tangent plane, y = z x x (right-handed)."""
    if not isinstance(landmarks, Landmarks):
        raise MissingLandmarkError(f"{name}: expected octreg.Landmarks(fovea, onh), got "
                                   f"{landmarks!r:.200}")
    foot = fovea_foot(ell, landmarks.fovea, origin)
    n = -ell.form @ (foot - ell.center)                 # inward: the gradient points out
    n /= np.linalg.norm(n)
    x = _tangent_toward(landmarks.onh - foot, n, name)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([x, np.cross(n, x), n])
    T[:3, 3] = foot
    return T


def _tangent_toward(v: np.ndarray, n: np.ndarray, name: str) -> np.ndarray:
    """Unit vector (3,) along v projected normal to the unit n, else MissingLandmarkError."""
    x = v - (v @ n) * n
    if not np.linalg.norm(x) > 1e-6 * np.linalg.norm(v):
        raise MissingLandmarkError(
            f"{name}: expected the ONH away from the normal through the fovea (it sets the "
            f"azimuth of the landmark frame), got the ONH {v} [m] from the fovea's foot, "
            f"along the normal {n}")
    return x / np.linalg.norm(x)


def fovea_foot(ell: Ellipsoid, fovea, origin=None) -> np.ndarray:
    """The point (3,) [m] where the line origin -> fovea meets ``ell`` nearest the fovea (the
    fovea's foot); origin None: the centre."""
    if origin is not None:
        return _foot_from(ell, np.asarray(fovea, dtype=float), np.asarray(origin, dtype=float))
    y = np.asarray(fovea, dtype=float) - ell.center
    s = np.linalg.norm((ell.rotation.T @ y) / ell.axes)
    if not s > 0:
        raise MissingLandmarkError(f"fovea: expected a point on the retina, away from the "
                                   f"ellipsoid centre {ell.center} [m], got it at the centre")
    return ell.center + y / s


def _foot_from(ell: Ellipsoid, fovea: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """The hit of the line origin -> fovea on ``ell`` nearest the fovea, (3,) [m]."""
    d = fovea - origin
    if not np.linalg.norm(d) > 0:
        raise MissingLandmarkError(f"fovea: expected a point on the retina, away from the "
                                   f"lines' origin {origin} [m], got it there")
    hits = _hits(origin, (d / np.linalg.norm(d))[None], ell, "the fovea's line")[0]
    return hits[np.argmin(np.linalg.norm(hits - fovea, axis=1))]


def _corrected(p: np.ndarray, emap: EllipsoidMap) -> np.ndarray:
    """Eq. 3 with ellipsoids: p + (j_tgt - j_src) along p -> origin, (N, 3) [m]."""
    src = emap.source
    origin = src.center if emap.origin is None else emap.origin
    d = origin - p
    norm = np.linalg.norm(d, axis=1, keepdims=True)
    if not (norm > 0).all():
        raise InvalidCloudError(
            f"ellipsoid_correction: expected points away from the lines' origin {origin} "
            f"[m] (the line to it has no direction), got {int((norm == 0).sum())} at it")
    d /= norm                                          # line direction, toward the origin
    if emap.origin is None:
        j_src = src.center - d / np.linalg.norm((d @ src.rotation) / src.axes, axis=1,
                                                keepdims=True)
    else:
        j_src = _lower_hits(origin, d, src, emap.normal)
    return p + (_lower_hits(origin, d, emap.target, emap.normal) - j_src)   # eq. 3


def _lower_hits(origin, d, ell: Ellipsoid, n) -> np.ndarray:
    """Hits (N, 3) of the lines origin + t d on ``ell``, the lower one along n of each pair."""
    hits = _hits(origin, d, ell, "lines toward the source centre")
    pick = np.argmin((hits - ell.center) @ n, axis=1)
    return hits[np.arange(len(d)), pick]


def _hits(origin, d, ell: Ellipsoid, what: str) -> np.ndarray:
    """Both hits (N, 2, 3) of the lines origin + t d (unit d (N, 3)) on ``ell``;
    RegistrationFailedError where a line misses it."""
    y0 = ((origin - ell.center) @ ell.rotation) / ell.axes      # unit-sphere coordinates
    e = (d @ ell.rotation) / ell.axes
    a, b = np.einsum("ij,ij->i", e, e), e @ y0
    disc = b * b - a * (y0 @ y0 - 1.0)
    if (disc < 0).any():
        raise RegistrationFailedError(
            f"ellipsoid_correction: {int((disc < 0).sum())} of {len(d)} {what} miss the "
            f"ellipsoid (semi-axes {ell.axes} m); expected a cloud within the correctable "
            f"field")
    root = np.sqrt(disc)
    t = np.stack([(-b - root) / a, (-b + root) / a], axis=1)
    return origin + t[..., None] * d[:, None, :]
