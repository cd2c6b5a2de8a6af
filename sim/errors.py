"""Exceptions raised by sim: every one is a ``SimError``, so a caller can catch sim's errors in
one clause. Each message says what was expected and what was given (and the valid choices)."""


class SimError(Exception):
    """Base class of every error raised by sim."""


class UnknownNameError(SimError, KeyError):
    """A preset, model or scenario name that does not exist; the message lists the choices."""

    def __str__(self) -> str:                     # KeyError would repr() the message
        return str(self.args[0]) if self.args else ""


class ConfigurationError(SimError, ValueError):
    """A setting or argument with a value sim cannot use (a spacing, a pose, a spec field)."""


class MotionError(SimError, ValueError):
    """A path or a motion parameter that cannot be executed."""


class UnreachableTargetError(SimError):
    """IK found no configuration within the joint limits that reaches the target."""


class OctError(SimError):
    """Bad OCT settings or a scene the OCT cannot image."""


class PenetrationError(SimError):
    """A driven path takes the instrument into the eye's tissue (retina, a wire, a refracting
    surface): the first sample that does, when, how deep and into which geom. ``index`` (int),
    ``time`` [s], ``depth`` [m] and ``geom`` (name) are kept as attributes."""

    def __init__(self, index: int, time: float, depth: float, geom: str):
        self.index, self.time, self.depth, self.geom = index, time, depth, geom
        super().__init__(f"the instrument penetrates {geom!r} at sample {index} "
                         f"(t = {time:.3f} s) by {depth * 1e6:.1f} µm; expected it to stay in "
                         f"the vitreous (clearance >= 0)")
