"""Exceptions raised by octreg; every message says what was expected and what was given.

Bad data (clouds, volumes, landmarks, transforms) and bad settings (parameters, configuration
fields) have their own classes: a ``ConfigurationError`` is fixed in the call or the scenario,
the others in the measurement.
"""


class OctregError(Exception):
    """Base class of every error raised by octreg."""


class ConfigurationError(OctregError, ValueError):
    """A parameter or setting has the wrong type, is out of range or names no valid choice."""


class InvalidModelError(ConfigurationError):
    """An unknown calibration model name, or an initial map that is not an AffineMap."""


class InvalidCloudError(OctregError, ValueError):
    """A point cloud (or point array) has the wrong shape, is empty or holds NaN/inf."""


class TooFewPointsError(InvalidCloudError):
    """A cloud has fewer points than the operation needs."""


class DegenerateFitError(OctregError):
    """The data do not determine the fitted model (collinear or planar points, singular maps)."""


class MissingLandmarkError(OctregError, ValueError):
    """A landmark the operation needs is absent or not a finite 3-vector."""


class RegistrationFailedError(OctregError):
    """A registration stage found no usable correspondences or left its domain."""


class MethodError(RegistrationFailedError):
    """A registration method raised, returned something that is not a pose or a mapping of
    the source points, returned NaN, or ran out of time."""


class LandmarkNotFoundError(OctregError):
    """No foveal pit, ONH cup or central wire was found where a landmark detector looked."""


class NeedleNotFoundError(OctregError):
    """No needle with a tip inside the volume was found."""


class TotalInternalReflectionError(OctregError, ValueError):
    """The beam cannot enter the lower medium: n1 sin(theta_i) > n2."""
