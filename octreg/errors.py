"""Exceptions raised by octreg; every message says what was expected and what was given."""


class OctregError(Exception):
    """Base class of every error raised by octreg."""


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
