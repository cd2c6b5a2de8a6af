"""A targeting scenario's ``[targeting]`` section resolved to SI once (``resolve``)."""

from __future__ import annotations

from dataclasses import dataclass

UM, MM = 1e-6, 1e-3


@dataclass(frozen=True)
class TargetingSpec:
    """sites: (name, x, y, standoff) [m] each (tangent coordinates about the fovea; the
    standoff along the instrument's axis); pick_noise [m] per lateral axis; registration
    "measured" | "exact"; approach [m]; speed [m/s]; servo_gain [1/s]; servo_tolerance [m];
    settle [s]; record_rate [Hz]."""

    sites: tuple[tuple[str, float, float, float], ...]
    pick_noise: float
    registration: str
    approach: float
    speed: float
    servo_gain: float
    servo_tolerance: float
    settle: float
    record_rate: float


def resolve(scn) -> TargetingSpec:
    """The ``targeting`` section of a TargetingScenario, SI."""
    t = scn.targeting
    return TargetingSpec(
        sites=tuple((s.name, s.x_mm * MM, s.y_mm * MM, s.standoff_mm * MM) for s in t.sites),
        pick_noise=t.pick_noise_um * UM, registration=t.registration,
        approach=t.approach_mm * MM, speed=t.speed_mm_s * MM, servo_gain=t.servo_gain,
        servo_tolerance=t.servo_tolerance_um * UM, settle=t.settle_s,
        record_rate=float(t.record_hz))
