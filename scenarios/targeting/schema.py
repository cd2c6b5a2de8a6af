"""Targeting scenario files (``kind = "targeting"``): a registration scenario (seed 000) and a
``[targeting]`` section. K sites on the retina are picked in the diagnostic OCT, mapped into the
robot's frame by the run's registration and reached by its robot (``scenarios.targeting``).

Site coordinates are tangent coordinates (x, y) [mm] of the eye frame about the fovea (the
visual axis is z), the same coordinates as the eye presets' features (``sim.eye``)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..registration.schema import Scenario
from ..strict import Name, Strict, count

SITE_RANGE_MM = 6.0           # |x|, |y| of a site: inside seed 000's 10 x 10 mm T1 field + 1 mm
# [mm] ERM grasp sites a ring about the fovea, clear of both presets' wires by >= 0.25 mm (the
# model eye's triangle, the porcine star's spokes at multiples of 60 deg): a test checks it
RING_MM, RING_ANGLES_DEG = 1.2, (30.0, 90.0, 150.0, 210.0, 270.0, 330.0)


class TargetSite(Strict):
    """One site picked in the diagnostic OCT: where on the retina, and how far short of it
    along the instrument's axis the tip is to stop."""

    name: Name
    x_mm: float = Field(ge=-SITE_RANGE_MM, le=SITE_RANGE_MM)
    y_mm: float = Field(ge=-SITE_RANGE_MM, le=SITE_RANGE_MM)
    standoff_mm: float = Field(1.0, ge=0.0, le=5.0)


def default_sites() -> tuple[TargetSite, ...]:
    """Six ERM grasp sites on a 1.2 mm ring about the fovea."""
    import numpy as np

    a = np.radians(RING_ANGLES_DEG)
    return tuple(TargetSite(name=f"ring{int(d):03d}", x_mm=round(RING_MM * float(np.cos(r)), 6),
                            y_mm=round(RING_MM * float(np.sin(r)), 6))
                 for d, r in zip(RING_ANGLES_DEG, a))


class TargetingSection(Strict):
    """What is targeted and how it is reached."""

    sites: tuple[TargetSite, ...] = Field(default_factory=default_sites, min_length=1,
                                          max_length=100)
    # the surgeon's click on a displayed B-scan, per lateral axis: about one fast-axis A-scan
    # pitch (seed 000's 24.4 µm; assumption); the pick then snaps to the nearest A-scan's
    # segmented surface, so the B-scan spacing (97.6 µm) adds its own quantisation
    pick_noise_um: float = Field(25.0, ge=0.0, le=2000.0)
    # "exact": the OCT -> robot map of the simulator's truth instead of the registration's
    # (an error-budget row only: the pipeline never sees it)
    registration: Literal["measured", "exact"] = "measured"
    approach_mm: float = Field(2.0, gt=0.0, le=10.0)       # pre-position before each site
    speed_mm_s: float = Field(1.0, gt=0.0, le=10.0)        # tip speed of the approach
    # seed 001's servo law (SHER): q_dot = gain J+ (x_d - x) until |x_d - x| < tolerance
    servo_gain: float = Field(2.0, gt=0.0, le=100.0)
    servo_tolerance_um: float = Field(1.0, gt=0.0, le=100.0)
    settle_s: float = Field(0.2, ge=0.0, le=10.0)          # SHER: held at the site, then judged
    record_hz: count(10, 10000) = 200      # RCM robot: tip samples of its path (clearance)


class TargetingScenario(Scenario):
    """A registration run, then its sites picked, mapped and reached."""

    kind: Literal["targeting"] = "targeting"
    targeting: TargetingSection = TargetingSection()

    @model_validator(mode="after")
    def _distinct_site_names(self):
        names = [s.name for s in self.targeting.sites]
        if len(set(names)) < len(names):
            raise ValueError(f"targeting.sites: expected distinct names, got {names}")
        return self
