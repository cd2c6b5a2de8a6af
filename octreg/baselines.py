"""Baseline registration methods, each a plugin method (``octreg.methods``): open3d's own
registrations with no curvature correction, to put beside seed 000's pipeline.

- ``o3d_icp``: seed 000's "w/o CC" as open3d runs it: the fovea/ONH initial alignment
  (eqs. 4–5) of the uncorrected cloud, then open3d's point-to-plane ``registration_icp`` with
  the paper's parameters (20 µm, 100 iterations, relative RMSE 1e-6).
- ``gicp``: the same initial alignment, then open3d's generalized ICP (plane-to-plane).
- ``fpfh_ransac``: landmark-free: FPFH features on voxel-downsampled clouds matched by RANSAC
  (open3d), then point-to-plane ICP; no annotation is used at all.

Every parameter is a key of ``params`` (the scenario's ``pipeline.params``) with the default
below; lengths in µm as in the scenario files. open3d is used as it comes: these are the
library's methods, not ours.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from .alignment import initial_alignment
from .errors import ConfigurationError
from .pipeline import SurfaceCloud
from .sphere import fit_sphere

UM = 1e-6
reg = o3d.pipelines.registration

O3D_ICP = {"max_distance_um": 20.0, "max_iterations": 100, "relative_rmse": 1e-6,
           "normal_neighbours": 10}
GICP = {"max_distance_um": 50.0, "max_iterations": 100, "relative_rmse": 1e-6}
FPFH_RANSAC = {"voxel_um": 200.0, "normal_radius_voxels": 2.0, "feature_radius_voxels": 5.0,
               "match_distance_voxels": 1.5, "ransac_iterations": 100000,
               "ransac_confidence": 0.999, "seed": 0, "icp_distance_um": 20.0,
               "icp_iterations": 100, "normal_neighbours": 10}


def o3d_icp(source: SurfaceCloud, target: SurfaceCloud, params: dict) -> np.ndarray:
    """(4, 4) T_target_source: initial alignment, then open3d point-to-plane ICP."""
    p = _params(params, O3D_ICP, "o3d_icp")
    src, tgt = _cloud(source.points), _with_normals(target.points, p["normal_neighbours"])
    result = reg.registration_icp(
        src, tgt, p["max_distance_um"] * UM, _aligned(source, target),
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(relative_rmse=p["relative_rmse"],
                                   max_iteration=int(p["max_iterations"])))
    return np.asarray(result.transformation)


def gicp(source: SurfaceCloud, target: SurfaceCloud, params: dict) -> np.ndarray:
    """(4, 4) T_target_source: initial alignment, then open3d generalized ICP."""
    p = _params(params, GICP, "gicp")
    result = reg.registration_generalized_icp(
        _cloud(source.points), _cloud(target.points), p["max_distance_um"] * UM,
        _aligned(source, target), reg.TransformationEstimationForGeneralizedICP(),
        reg.ICPConvergenceCriteria(relative_rmse=p["relative_rmse"],
                                   max_iteration=int(p["max_iterations"])))
    return np.asarray(result.transformation)


def fpfh_ransac(source: SurfaceCloud, target: SurfaceCloud, params: dict) -> np.ndarray:
    """(4, 4) T_target_source from FPFH + RANSAC, refined by point-to-plane ICP; landmarks
    unused."""
    p = _params(params, FPFH_RANSAC, "fpfh_ransac")
    voxel = p["voxel_um"] * UM
    (src, f_src), (tgt, f_tgt) = _features(source.points, p), _features(target.points, p)
    o3d.utility.random.seed(int(p["seed"]))
    # its "too few correspondences after mutual filter" warning would flood a sweep's console
    with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):
        coarse = reg.registration_ransac_based_on_feature_matching(
            src, tgt, f_src, f_tgt, True, p["match_distance_voxels"] * voxel,
            reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnDistance(p["match_distance_voxels"] * voxel)],
            reg.RANSACConvergenceCriteria(int(p["ransac_iterations"]),
                                          p["ransac_confidence"]))
    fine = reg.registration_icp(
        _cloud(source.points), _with_normals(target.points, p["normal_neighbours"]),
        p["icp_distance_um"] * UM, coarse.transformation,
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=int(p["icp_iterations"])))
    return np.asarray(fine.transformation)


def _aligned(source: SurfaceCloud, target: SurfaceCloud) -> np.ndarray:
    """Seed 000's initial alignment (eqs. 4–5) of the uncorrected source."""
    return initial_alignment(source.points, source.landmarks, target.landmarks,
                             fit_sphere(source.points), fit_sphere(target.points))


def _features(points: np.ndarray, p: dict):
    """(downsampled cloud with normals, its FPFH features)."""
    voxel = p["voxel_um"] * UM
    pcd = _cloud(points).voxel_down_sample(voxel)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(
        radius=p["normal_radius_voxels"] * voxel, max_nn=30))
    feature = reg.compute_fpfh_feature(pcd, o3d.geometry.KDTreeSearchParamHybrid(
        radius=p["feature_radius_voxels"] * voxel, max_nn=100))
    return pcd, feature


def _cloud(points: np.ndarray) -> o3d.geometry.PointCloud:
    return o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))


def _with_normals(points: np.ndarray, neighbours: int) -> o3d.geometry.PointCloud:
    pcd = _cloud(points)
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(int(neighbours)))
    return pcd


def _params(params: dict, defaults: dict, name: str) -> dict:
    """defaults updated by params; ConfigurationError for a key the method does not have."""
    unknown = sorted(set(params) - set(defaults))
    if unknown:
        raise ConfigurationError(f"{name}: unknown parameter(s) {unknown}; valid: "
                                 f"{sorted(defaults)}")
    return defaults | dict(params)
