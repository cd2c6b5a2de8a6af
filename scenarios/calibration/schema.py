"""Calibration scenario files (seed 001): the same strict rules as ``scenarios.schema`` (unknown
keys are errors, units in the key names), one section per stage of the run.

    kind = "calibration"
    [target]       board | retina, how many targets and where they are picked
    [scanner]      the OCT: grid, scan law and fan length (the distortion knob), noise
    [calibration]  how many robot positions, the working band, the map model
    [tips]         how the tip is found: "manual" (an annotator with noise) and/or "automatic"
    [robot]        seed 001's servo: gain, tolerance, encoder resolution
    [refraction]   dewarping on/off and the index it assumes
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from ..strict import Name, Seed, Strict, count

TIP_SOURCES = ("manual", "automatic")


class TargetSection(Strict):
    name: Literal["board", "retina"]
    n_targets: int = Field(10, ge=1, le=50)
    above_hole_um: float = Field(50.0, ge=0.0, le=1000.0)  # board: "slightly above the holes"
    subretinal_fraction: float = Field(0.8, gt=0.0, lt=1.0)   # retina: of ILM -> RPE (image)
    margin_um: float = Field(250.0, ge=0.0, le=1400.0)  # targets this far inside the field


class ScannerSection(Strict):
    # U x V x W voxels over 3 x 3.69 x 3 mm
    grid: tuple[count(16, 2048), count(16, 4096), count(16, 2048)] = (512, 1024, 512)
    scan_law: Literal["fan", "tangent", "telecentric"] = "fan"
    scan_length_mm: float = Field(150.0, ge=5.0, le=10000.0)  # fan pivot above the target
    snr_db: float = Field(40.0, gt=0.0, le=120.0)


class CalibrationSection(Strict):
    n_points: int = Field(9, ge=4, le=64)
    model: Literal["affine", "similarity"] = "affine"
    band_fraction: float = Field(1 / 6, gt=0.0, le=0.6)  # of the depth range, above the target
    clearance_um: float = Field(100.0, ge=0.0, le=3000.0)  # lowest calibration tip above it
    margin_um: float = Field(250.0, ge=0.0, le=1400.0)  # from the U and W borders


class TipsSection(Strict):
    sources: tuple[Literal["manual", "automatic"], ...] = TIP_SOURCES
    manual_noise_um: float = Field(8.0, ge=0.0, le=1000.0)  # annotator, per axis, 1 sigma
    threshold: int = Field(128, ge=1, le=255)           # automatic detector, uint8 level
    layers: Literal["first", "shadow"] = "first"        # its layer rule (octreg.needle)
    layer_tolerance_um: float = Field(20.0, gt=0.0, le=1000.0)  # depth band of that rule

    @model_validator(mode="after")
    def _some_source(self):
        if not self.sources or len(set(self.sources)) != len(self.sources):
            raise ValueError(f"expected one or both of {list(TIP_SOURCES)} without repeats, "
                             f"got {list(self.sources)}")
        return self


class ServoSection(Strict):
    gain: float = Field(2.0, gt=0.0, le=100.0)          # alpha of q_dot = alpha J+ (x_d - x)
    tolerance_um: float = Field(1.0, gt=0.0, le=1000.0)


class RefractionSection(Strict):
    dewarp: bool = True
    n_tissue: float = Field(1.33, ge=1.0, le=3.0)       # the index dewarping assumes


class CalibrationScenario(Strict):
    """One calibration and targeting run (seed 001)."""

    name: Name
    kind: Literal["calibration"]
    seed: Seed = 0
    target: TargetSection
    scanner: ScannerSection = ScannerSection()
    calibration: CalibrationSection = CalibrationSection()
    tips: TipsSection = TipsSection()
    robot: ServoSection = ServoSection()
    refraction: RefractionSection = RefractionSection()
