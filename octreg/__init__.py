"""octreg: registration and calibration core of eyesim (numpy, scipy, open3d only).

Seed 000: curvature-corrected registration of diagnostic OCT with iiOCT.
Seed 001: needle-tip localisation, the OCT -> robot map, refraction dewarping.
"""

from .alignment import initial_alignment
from .calibration import AffineMap, calibration_positions, fit_affine_lm
from .clouds import iioct_points
from .cpd import NonrigidResult, cpd_nonrigid, transfer_displacements
from .curvature import correct_curvature, target_sphere_center
from .errors import (
                     ConfigurationError,
                     DegenerateFitError,
                     InvalidCloudError,
                     InvalidModelError,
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
from .metrics import (
                     chamfer_distance,
                     crop_to_cylinder,
                     mfme,
                     nearest_distances,
                     overlap_radius,
                     target_registration_error,
)
from .methods import Method, register_with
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
    "AffineMap", "ConfigurationError", "InvalidModelError", "LocalSurface", "NeedleNotFoundError",
    "ThresholdTipDetector", "TipDetection", "TipDetector", "TotalInternalReflectionError",
    "calibration_positions", "dewarp", "fit_affine_lm", "local_surface", "locate_tip",
    "snell_angle", "NonrigidResult", "cpd_nonrigid", "transfer_displacements",
    "DegenerateFitError", "ICPConfig", "InvalidCloudError", "Landmarks", "MissingLandmarkError",
    "CPDConfig", "OctregError", "PipelineResult", "R_ZUP_OCT", "RegistrationConfig", "RegistrationFailedError",
    "RegistrationResult", "Sphere", "SurfaceCloud", "TooFewPointsError", "chamfer_distance",
    "correct_curvature", "crop_to_cylinder", "cscan_surface", "estimate_normals", "fit_sphere",
    "icp_point_to_plane", "iioct_points", "initial_alignment", "mfme", "mscan_distances",
    "nearest_distances", "overlap_radius", "register", "target_registration_error",
    "target_sphere_center", "to_zup", "Method", "MethodError", "register_with",
]
