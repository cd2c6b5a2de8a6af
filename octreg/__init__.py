"""octreg: registration and calibration core of eyesim (numpy, scipy, open3d only).

Seed 000: curvature-corrected registration of diagnostic OCT with iiOCT.
Seed 001: needle-tip localisation, the OCT -> robot map, refraction dewarping.
"""

from .alignment import initial_alignment
from .auto_landmarks import detect_landmarks
from .calibration import AffineMap, calibration_positions, fit_affine_lm
from .clouds import iioct_points
from .cpd import NonrigidResult, cpd_nonrigid, transfer_displacements
from .curvature import correct_curvature, target_sphere_center
from .curvature_ellipsoid import EllipsoidMap, ellipsoid_correction, ellipsoid_map
from .ellipsoid import Ellipsoid, fit_ellipsoid
from .errors import (
                     ConfigurationError,
                     DegenerateFitError,
                     InvalidCloudError,
                     InvalidModelError,
                     LandmarkNotFoundError,
                     MethodError,
                     MissingLandmarkError,
                     NeedleNotFoundError,
                     OctregError,
                     RegistrationFailedError,
                     TooFewPointsError,
                     TotalInternalReflectionError,
)
from .icp import RegistrationResult, estimate_normals, icp_point_to_plane
from .landmarks import Landmarks
from .methods import Method, register_with
from .metrics import (
                     chamfer_distance,
                     crop_to_cylinder,
                     mfme,
                     nearest_distances,
                     overlap_radius,
                     target_registration_error,
)
from .needle import ThresholdTipDetector, TipDetection, TipDetector, locate_tip
from .pipeline import (
                     CPDConfig,
                     ICPConfig,
                     PipelineResult,
                     RegistrationConfig,
                     SurfaceCloud,
                     register,
)
from .refraction import LocalSurface, dewarp, local_surface, snell_angle
from .segmentation import R_ZUP_OCT, cscan_surface, mscan_distances, to_zup
from .sphere import Sphere, fit_sphere

__all__ = [
    "AffineMap", "calibration_positions", "chamfer_distance", "ConfigurationError",
    "correct_curvature", "cpd_nonrigid", "CPDConfig", "crop_to_cylinder", "cscan_surface",
    "DegenerateFitError", "detect_landmarks", "dewarp", "Ellipsoid", "ellipsoid_correction",
    "ellipsoid_map", "EllipsoidMap", "estimate_normals", "fit_affine_lm", "fit_ellipsoid",
    "fit_sphere", "icp_point_to_plane", "ICPConfig", "iioct_points", "initial_alignment",
    "InvalidCloudError", "InvalidModelError", "LandmarkNotFoundError", "Landmarks",
    "local_surface", "LocalSurface", "locate_tip", "Method", "MethodError", "mfme",
    "MissingLandmarkError", "mscan_distances", "nearest_distances", "NeedleNotFoundError",
    "NonrigidResult", "OctregError", "overlap_radius", "PipelineResult", "R_ZUP_OCT", "register",
    "register_with", "RegistrationConfig", "RegistrationFailedError", "RegistrationResult",
    "snell_angle", "Sphere", "SurfaceCloud", "target_registration_error", "target_sphere_center",
    "ThresholdTipDetector", "TipDetection", "TipDetector", "to_zup", "TooFewPointsError",
    "TotalInternalReflectionError", "transfer_displacements",
]
