"""The simulated annotator's settings, SI (``scenarios.registration.annotator`` draws from
them; ``specs.resolve`` makes them from a scenario)."""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import ConfigurationError


@dataclass(frozen=True)
class AnnotatorSpec:
    """The simulated annotator's error model per landmark, SI (the models and the sources of
    their spreads: ``scenarios.registration.landmarks``). The defaults are the first release's
    annotator: every landmark "gaussian".

    sigma: per-axis Gaussian error [m] of the "gaussian" models (truth + N(0, sigma), the
    nearest cloud point).
    fovea: "gaussian" | "pit": a click uniform on the pit's floor within the depth resolution
    (depth_oct, depth_iioct [m]) of its bottom; an eye whose fovea is a wire (porcine): its
    top clicked like a lone wire's fiducial.
    onh: "gaussian" | "centre": the disc's centre clicked, per-axis std onh_centre_fraction x
    the disc diameter | "boundary": onh_rim_points clicked on the disc margin, radial std
    onh_rim_fraction x the disc radius, the centre of the circle fitted to them.
    fiducials: "gaussian" | "click": on the wire top at the crossing (partial volume) |
    "fitted": wire_points clicked along each wire up to wire_span [m] from the crossing, lines
    fitted and intersected. A fiducial on a lone wire is clicked at the wire's middle, along-wire
    std wire_midpoint_fraction x its length ("fitted": projected onto the wire's fitted line).
    landmarks: "annotated" (the models above) | "auto": fovea and ONH found in each cloud by
    ``octreg.detect_landmarks`` (the fiducials stay annotated: they judge, not register).
    """

    FOVEA_MODELS = ("gaussian", "pit")                 # class constants, not fields
    LANDMARK_SOURCES = ("annotated", "auto")
    ONH_MODELS = ("gaussian", "centre", "boundary")
    FIDUCIAL_MODELS = ("gaussian", "click", "fitted")

    sigma: float
    fovea: str = "gaussian"
    onh: str = "gaussian"
    fiducials: str = "gaussian"
    depth_oct: float = 2.8e-6
    depth_iioct: float = 12.5e-6
    onh_centre_fraction: float = 0.05
    onh_rim_fraction: float = 0.052
    onh_rim_points: int = 8
    wire_points: int = 16
    wire_span: float = 0.8e-3
    wire_midpoint_fraction: float = 0.02
    landmarks: str = "annotated"

    def __post_init__(self):
        for name, ok, expected in self._checks():
            if not ok:
                raise ConfigurationError(f"AnnotatorSpec.{name}: expected {expected}, got "
                                         f"{getattr(self, name)!r}")

    def _checks(self) -> tuple[tuple[str, bool, str], ...]:
        """(field, valid, what it must be) for every field."""
        def number(v, low, strict=False):
            real = isinstance(v, (int, float)) and not isinstance(v, bool) and abs(v) < 1e300
            return real and (v > low if strict else v >= low)

        def whole(v, low):
            return isinstance(v, int) and not isinstance(v, bool) and v >= low

        return (("fovea", self.fovea in self.FOVEA_MODELS, f"one of {list(self.FOVEA_MODELS)}"),
                ("landmarks", self.landmarks in self.LANDMARK_SOURCES,
                 f"one of {list(self.LANDMARK_SOURCES)}"),
                ("onh", self.onh in self.ONH_MODELS, f"one of {list(self.ONH_MODELS)}"),
                ("fiducials", self.fiducials in self.FIDUCIAL_MODELS,
                 f"one of {list(self.FIDUCIAL_MODELS)}"),
                ("sigma", number(self.sigma, 0), "a finite number >= 0 m"),
                ("depth_oct", number(self.depth_oct, 0, True), "a finite number > 0 m"),
                ("depth_iioct", number(self.depth_iioct, 0, True), "a finite number > 0 m"),
                ("onh_centre_fraction", number(self.onh_centre_fraction, 0), "a number >= 0"),
                ("onh_rim_fraction", number(self.onh_rim_fraction, 0), "a number >= 0"),
                ("onh_rim_points", whole(self.onh_rim_points, 3), "an integer >= 3"),
                ("wire_points", whole(self.wire_points, 4), "an integer >= 4"),
                ("wire_span", number(self.wire_span, 0, True), "a finite number > 0 m"),
                ("wire_midpoint_fraction", number(self.wire_midpoint_fraction, 0),
                 "a number >= 0"))
