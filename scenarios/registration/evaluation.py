"""Ground-truth evaluation of a registration run: the only place where the simulator's exact
truth (the eye's true radius and fiducials, the OCT image <-> world map) meets a result.

Besides the true TRE it measures the floors the paper-style figures sit on: ``cd_floor_um``,
the Chamfer distance (eq. 8) of the segmented OCT A-scans placed at their true surface points
against the same iiOCT reference and crop — what perfectly placed points score —, the
segmentation error of the OCT surface and the annotation error of every landmark.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from octreg import PipelineResult, SurfaceCloud, chamfer_distance, to_zup
from sim.deformation import displacement
from sim.frames import apply


def true_fiducial_tre(result: PipelineResult, fiducials_source_true: np.ndarray,
                      fiducials_target_true: np.ndarray) -> np.ndarray:
    """Per-fiducial target registration error (K,) [m]: exact source-frame fiducials mapped by
    the registration (CC + pose) against their exact target-frame positions."""
    mapped = result.map_points(fiducials_source_true)
    return np.linalg.norm(mapped - np.asarray(fiducials_target_true), axis=1)


def truth_figures(result: PipelineResult, eye_truth, cscan, source_scale=None,
                  T_measured_world: np.ndarray | None = None, oct_truth=None,
                  scan=None, T_mean: np.ndarray | None = None) -> dict:
    """tre_um: the mean true TRE of the fiducials; radius_true_mm: the eye's true radius.
    ``eye_truth``: the scene's EyeTruth (world frame); ``cscan``: the OCT C-scan (its truth
    maps world points into the image); source_scale: (3,) the factors the pipeline's source
    cloud was scaled by (z-up axes) against the true voxel size (None: 1); T_measured_world:
    the robot's measured frame (``measured_frame``; None: the world), where the registration
    maps to and where the robot would be sent; oct_truth: the EyeTruth (world) at the
    diagnostic OCT if the eye changed before surgery (None: ``eye_truth``).

    tre_reach_um: the same against each fiducial where it was when the run's iiOCT ``scan``
    passed nearest to it (``reach_positions``: a mobile eye that the instrument turns is not
    at its mean pose ``T_mean`` where the instrument works); equal to tre_um for a fixed eye."""
    at_oct = eye_truth if oct_truth is None else oct_truth
    fid_oct = to_zup(cscan.truth.world_to_image(at_oct.fiducials))
    if source_scale is not None:
        fid_oct = fid_oct * np.asarray(source_scale)
    tre = true_fiducial_tre(result, fid_oct, in_frame(T_measured_world, eye_truth.fiducials))
    reach = reach_positions(scan, T_mean, eye_truth.fiducials)
    tre_reach = true_fiducial_tre(result, fid_oct, in_frame(T_measured_world, reach))
    return {"tre_um": float(tre.mean() * 1e6), "tre_um_per_fiducial": (tre * 1e6).tolist(),
            "tre_reach_um": float(tre_reach.mean() * 1e6),
            "radius_true_mm": eye_truth.radius * 1e3}


def reach_positions(scan, T_mean: np.ndarray | None, points: np.ndarray) -> np.ndarray:
    """(K, 3) world points [m] given at the eye's mean pose ``T_mean`` (``eye_pose``), each
    carried to the eye's pose at the record of the iiOCT ``scan`` whose exact retina hit lies
    nearest to it: where the point was when the instrument was there. ``points`` unchanged for
    a fixed eye (or no scan)."""
    p = np.asarray(points, dtype=float)
    poses = None if scan is None else scan.motion.truth.eye_poses
    if poses is None or T_mean is None:
        return p
    ok = np.isfinite(scan.mscan.truth.distance)
    if not ok.any():
        return p
    hits = scan.mscan.truth.points[ok]
    nearest = cKDTree(hits).query(p)[1]
    T = poses[ok][nearest] @ np.linalg.inv(T_mean)              # (K, 4, 4) mean -> then
    return np.einsum("kij,kj->ki", T[:, :3, :3], p) + T[:, :3, 3]


def true_fiducials(eye_truth) -> np.ndarray:
    """(K, 3) the exact fiducial points, world frame [m] (for the recording)."""
    return np.asarray(eye_truth.fiducials)


def measured_frame(reference) -> np.ndarray:
    """(4, 4) the rigid map of true world points into the frame the robot measures in, fitted
    (Kabsch) over the iiOCT reference's samples: their exact hit points against the points the
    rig computed (eq. 1 from encoder poses). With an exact robot: the identity up to noise.
    A registration can at best recover this frame; what it leaves is the robot's non-rigid
    error."""
    truth = reference.scan.mscan.truth.points[reference.valid]
    measured = reference.points
    ct, cm = truth.mean(axis=0), measured.mean(axis=0)
    U, _, Vt = np.linalg.svd((truth - ct).T @ (measured - cm))
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T))])
    T = np.eye(4)
    T[:3, :3] = Vt.T @ D @ U.T
    T[:3, 3] = cm - T[:3, :3] @ ct
    return T


def eye_pose(scan, T_rest: np.ndarray) -> np.ndarray:
    """(4, 4) T_world_eye where the iiOCT ``scan`` (``sim.scan.IioctScan``) saw the eye: the
    mean of its mobile eye's poses at the records (rotation mean, mean translation): the
    rigid pose a registration of that cloud can at best recover. ``T_rest`` itself for a fixed
    eye."""
    poses = scan.motion.truth.eye_poses
    if poses is None:
        return T_rest
    T = np.eye(4)
    T[:3, :3] = Rotation.from_matrix(poses[:, :3, :3]).mean().as_matrix()
    T[:3, 3] = poses[:, :3, 3].mean(axis=0)
    return T


def eye_motion_rms(scan, T_mean: np.ndarray) -> float:
    """RMS [m] over the records with a hit of how far each retina point the fibre hit lies from
    where it would have been with the eye at ``T_mean`` (``eye_pose``): the smear of the iiOCT
    cloud by the eye's motion during the scan, which no rigid registration can remove. 0 for a
    fixed eye."""
    poses, hits = scan.motion.truth.eye_poses, scan.mscan.truth.points
    ok = np.isfinite(scan.mscan.truth.distance)
    if poses is None or not ok.any():
        return 0.0
    T = T_mean @ np.linalg.inv(poses[ok])                        # (K, 4, 4) now -> mean
    at_mean = np.einsum("kij,kj->ki", T[:, :3, :3], hits[ok]) + T[:, :3, 3]
    return float(np.sqrt(np.mean(np.sum((at_mean - hits[ok]) ** 2, axis=1))))


def in_frame(T: np.ndarray | None, points: np.ndarray) -> np.ndarray:
    """points (N, 3) mapped by T (4, 4), or unchanged for None."""
    p = np.asarray(points, dtype=float)
    return p if T is None else apply(T, p)


def true_positions(cscan, pixels: np.ndarray) -> np.ndarray:
    """World points (K, 3) [m] where the voxels ``pixels`` (K, 3) (u, v, w indices) of the
    C-scan really are (along their A-scans)."""
    return cscan.truth.image_to_world(np.asarray(pixels, dtype=float) * cscan.truth.voxel_size)


def floor_points(cscan, pixels: np.ndarray, moved=None) -> np.ndarray:
    """(K', 3) world points [m] where the segmented A-scans of ``pixels`` (K, 3) (u, v, w)
    really meet the retina — their true first-surface points, A-scans without one dropped —;
    moved: (EyeSpec at the OCT, at surgery, T_world_eye) when the eye changed in between:
    each point is carried to its place at surgery (``sim.deformation.displacement``)."""
    hits = cscan.truth.hits_world[pixels[:, 0], pixels[:, 2]]
    hits = hits[np.isfinite(hits[:, 0])]
    return carried(hits, moved)


def floor_figures(points: np.ndarray, reference: np.ndarray, crop_radius, axis_xy: np.ndarray,
                  T_measured_world: np.ndarray | None = None) -> dict:
    """cd_floor_um: eq. 8 of perfectly placed OCT points (``floor_points``, (K, 3) world [m])
    against the reference (M, 3) [m] in the run's crop (radius [m] or "auto") about
    ``axis_xy`` (2,) [m]: the metric's sampling floor (perfect segmentation and
    registration); placed in the robot's measured frame ``T_measured_world`` if given."""
    placed = in_frame(T_measured_world, points)
    cd = chamfer_distance(placed, reference, crop_radius, axis_xy=axis_xy)
    return {"cd_floor_um": cd * 1e6}


def carried(points: np.ndarray, moved=None) -> np.ndarray:
    """World retina points (N, 3) [m] at the diagnostic OCT carried to surgery; moved as in
    ``floor_points`` (None: the eye did not change)."""
    return points if moved is None else points + _displacement(points, *moved)


def _displacement(points: np.ndarray, before, after, T_world_eye: np.ndarray) -> np.ndarray:
    """(N, 3) world displacement of the retina points (N, 3) [m] of ``before`` to ``after``."""
    R, t = T_world_eye[:3, :3], T_world_eye[:3, 3]
    xy = before.tangent_xy((points - t) @ R)
    return displacement(before, after, xy) @ R.T


def segmentation_figures(cscan, pixels: np.ndarray) -> dict:
    """The segmented OCT surface against the true first surface, per A-scan: RMS and 99th
    percentile of the distance along the beam [µm] where both exist, the mean signed error
    (> 0: deeper than the truth), and the A-scans missed (a true surface in the window, none
    segmented) and falsely segmented (nothing there)."""
    truth = cscan.truth
    n_depth = cscan.volume.shape[1]
    v_true = truth.surface_v
    in_window = np.isfinite(v_true) & (v_true >= -0.5) & (v_true < n_depth - 0.5)
    u, w = pixels[:, 0], pixels[:, 2]
    both = in_window[u, w]
    err = np.linalg.norm(true_positions(cscan, pixels[both]) - truth.hits_world[u[both], w[both]],
                         axis=1)
    sign = np.sign(pixels[both, 1] - v_true[u[both], w[both]])
    segmented = np.zeros_like(in_window)
    segmented[u, w] = True
    rms = float(np.sqrt(np.mean(err ** 2))) if len(err) else float("nan")
    return {"segmentation_error_um": rms * 1e6,
            "segmentation_p99_um": float(np.percentile(err, 99)) * 1e6 if len(err) else
            float("nan"),
            "segmentation_bias_um": float(np.mean(sign * err)) * 1e6 if len(err) else
            float("nan"),
            "n_segmentation_missed": int((in_window & ~segmented).sum()),
            "n_segmentation_false": int((~in_window[u, w]).sum())}


def annotation_figures(source: SurfaceCloud, target: SurfaceCloud, eye_truth, cscan,
                       T_measured_world: np.ndarray | None = None, oct_truth=None) -> dict:
    """annotation_error_um: distance [µm] of every annotated landmark from the truth, in the
    OCT image (source, true voxel size; z-up) and in the iiOCT clouds (target, world; its
    fiducials picked in the evaluation reference): fovea, onh and the mean over the fiducials,
    per modality; the iiOCT truth in the robot's measured frame if given."""
    at_oct = eye_truth if oct_truth is None else oct_truth
    truth_oct = to_zup(cscan.truth.world_to_image(
        np.vstack([at_oct.fovea, at_oct.onh, at_oct.fiducials])))
    truth_iioct = in_frame(T_measured_world,
                           np.vstack([eye_truth.fovea, eye_truth.onh, eye_truth.fiducials]))

    def errors(fovea, onh, fiducials, true):
        d = np.linalg.norm(np.vstack([fovea, onh, fiducials]) - true, axis=1) * 1e6
        return {"fovea": float(d[0]), "onh": float(d[1]),
                "fiducials": float(d[2:].mean()) if len(d) > 2 else float("nan")}

    oct_err = errors(source.landmarks.fovea, source.landmarks.onh, source.fiducials, truth_oct)
    ii_err = errors(target.landmarks.fovea, target.landmarks.onh, target.fiducials, truth_iioct)
    return {"annotation_error_um": {f"{k}_oct": v for k, v in oct_err.items()}
            | {f"{k}_iioct": v for k, v in ii_err.items()}}

