"""Initial alignment, eqs. 4–5 of seed 000.

1. translate the OCT cloud so that the foveas coincide;
2. tilt it (Rodrigues' rotation) so that n_oct = c_oct - p_f,oct points along
   n_iioct = c_iioct - p_f,iioct;
3. rotate it about the visual axis through the fovea (eq. 4) so that the ONHs line up in the
   plane normal to that axis, i.e. the x–y plane when the iiOCT bowl opens toward +z.

Eq. 5 as printed takes arccos of the normalised dot product, which gives |phi| only: a source
rotated by -30° would be turned by +30° more. The angle here is atan2 of the cross product along
the axis and the dot product, which carries the sign and stays accurate near 0° and 180°.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .errors import MissingLandmarkError, OctregError
from .landmarks import Landmarks
from .sphere import Sphere, as_sphere
from .validation import as_points


def initial_alignment(src_points, src_landmarks: Landmarks, tgt_landmarks: Landmarks,
                      sphere_src: Sphere, sphere_tgt: Sphere) -> np.ndarray:
    """Return the (4, 4) ``T_target_source`` of the initial alignment (eqs. 4–5).

    src_points: (N, 3) source cloud [m], used to check that it is a bowl opening toward its
    sphere centre. Spheres are those fitted in each cloud's own frame.
    """
    src = as_points(src_points, "initial_alignment src_points")
    _require_landmarks(src_landmarks, "src_landmarks")
    _require_landmarks(tgt_landmarks, "tgt_landmarks")
    sphere_src = as_sphere(sphere_src, "sphere_src")
    sphere_tgt = as_sphere(sphere_tgt, "sphere_tgt")
    n_src = _fovea_to_centre(sphere_src, src_landmarks, "source")
    n_tgt = _fovea_to_centre(sphere_tgt, tgt_landmarks, "target")
    _check_bowl(src, src_landmarks.fovea, n_src)
    R_tilt = rotation_between(n_src, n_tgt)                       # Rodrigues
    axis = n_tgt / np.linalg.norm(n_tgt)                          # the visual axis
    onh_src = R_tilt @ (src_landmarks.onh - src_landmarks.fovea)
    onh_tgt = tgt_landmarks.onh - tgt_landmarks.fovea
    phi = signed_angle_about(onh_src, onh_tgt, axis)              # eq. 5, with its sign
    R = Rotation.from_rotvec(phi * axis).as_matrix() @ R_tilt     # eq. 4
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = tgt_landmarks.fovea - R @ src_landmarks.fovea      # foveas coincide
    return T


def _fovea_to_centre(sphere: Sphere, lm: Landmarks, name: str) -> np.ndarray:
    """n = c - p_f (eq. 4's axis); MissingLandmarkError when the fovea is at the centre."""
    n = sphere.center - lm.fovea
    if not np.linalg.norm(n) > 0:
        raise MissingLandmarkError(
            f"initial_alignment: expected the {name} fovea on the retina, away from its sphere "
            f"centre, got the fovea at the centre {sphere.center} [m] (no visual axis)")
    return n


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3x3) taking direction a onto direction b (Rodrigues)."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    cross = np.cross(a, b)
    angle = np.arctan2(np.linalg.norm(cross), a @ b)
    if np.linalg.norm(cross) < 1e-12:
        if a @ b > 0:
            return np.eye(3)
        cross = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])     # antiparallel: any normal
    return Rotation.from_rotvec(angle * cross / np.linalg.norm(cross)).as_matrix()


def signed_angle_about(a: np.ndarray, b: np.ndarray, axis: np.ndarray) -> float:
    """Signed angle [rad] turning a onto b about the unit ``axis``, both projected normal to it."""
    pa = a - (a @ axis) * axis
    pb = b - (b @ axis) * axis
    scale = max(np.linalg.norm(a), np.linalg.norm(b))
    if min(np.linalg.norm(pa), np.linalg.norm(pb)) <= 1e-6 * scale:   # = 0: ONH at the fovea
        raise MissingLandmarkError(
            "initial_alignment: the ONH lies on the visual axis through the fovea, so the "
            "rotation about it is undetermined; expected an ONH away from the fovea")
    return float(np.arctan2(axis @ np.cross(pa, pb), pa @ pb))


def _require_landmarks(lm, name: str) -> None:
    if not isinstance(lm, Landmarks):
        raise MissingLandmarkError(f"{name}: expected octreg.Landmarks(fovea, onh), got {lm!r}")


def _check_bowl(src: np.ndarray, fovea: np.ndarray, n: np.ndarray) -> None:
    """A bowl opening toward its centre rises from the fovea toward it: (mean - fovea)·n > 0."""
    if (src.mean(axis=0) - fovea) @ n <= 0:
        raise OctregError(
            "initial_alignment: expected the source cloud to be a bowl opening toward its "
            "sphere centre (rising from the fovea toward it); got a cloud curving away — is "
            "the sphere fitted to this cloud, and the fovea on it?")
