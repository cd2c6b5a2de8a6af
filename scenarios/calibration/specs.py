"""A calibration scenario (seed 001) resolved to frozen SI specs, once: the only place where
its units are converted. The scene, the detector and every stage of the run take these.

    specs = resolve(load("scenarios/files/calibration/board.toml"))
"""

from __future__ import annotations

from dataclasses import dataclass

from octreg import ThresholdTipDetector
from sim.calibration.scene import CalibSceneSpec

from .schema import CalibrationScenario

UM, MM = 1e-6, 1e-3


@dataclass(frozen=True)
class RigSpec:
    """The scene: target ("board" | "retina"), its geometry and scan law, the volume's
    U x V x W voxels and the OCT's SNR [dB]."""

    target: str
    scene: CalibSceneSpec
    grid: tuple[int, int, int]
    snr_db: float


@dataclass(frozen=True)
class TargetSpec:
    """Targets: how many; board: above_hole [m] above the hole in the image; retina:
    subretinal_fraction of the displayed ILM -> RPE distance; margin [m] inside the field."""

    n_targets: int
    above_hole: float
    subretinal_fraction: float
    margin: float


@dataclass(frozen=True)
class BandSpec:
    """Calibration positions: n_points in the working band (band_fraction of the depth range
    above the target, ending clearance [m] above it, margin [m] from the U and W borders);
    model: the map ("affine" | "similarity")."""

    n_points: int
    model: str
    band_fraction: float
    clearance: float
    margin: float


@dataclass(frozen=True)
class TipSpec:
    """How tips are found: sources ("manual", "automatic"); the annotator's error sigma [m]
    per axis; the automatic detector; threshold: the uint8 level of the segmented surface."""

    sources: tuple[str, ...]
    sigma: float
    detector: ThresholdTipDetector
    threshold: int


@dataclass(frozen=True)
class ServoSpec:
    """Seed 001's controller: gain alpha of q_dot = alpha J+ (x_d - x), tolerance [m]."""

    gain: float
    tolerance: float


@dataclass(frozen=True)
class RefractionSpec:
    """Dewarping (eqs. 3-4 of seed 001) on or off and the tissue index it assumes."""

    dewarp: bool
    n_tissue: float


@dataclass(frozen=True)
class CalibrationSpecs:
    name: str
    seed: int
    rig: RigSpec
    target: TargetSpec
    band: BandSpec
    tips: TipSpec
    servo: ServoSpec
    refraction: RefractionSpec


def resolve(scn: CalibrationScenario) -> CalibrationSpecs:
    """The scenario's specs, SI."""
    s, t, c, tips = scn.scanner, scn.target, scn.calibration, scn.tips
    return CalibrationSpecs(
        name=scn.name, seed=scn.seed,
        rig=RigSpec(t.name, CalibSceneSpec(scan_law=s.scan_law, scan_length=s.scan_length_mm * MM),
                    tuple(s.grid), s.snr_db),
        target=TargetSpec(t.n_targets, t.above_hole_um * UM, t.subretinal_fraction,
                          t.margin_um * UM),
        band=BandSpec(c.n_points, c.model, c.band_fraction, c.clearance_um * UM,
                      c.margin_um * UM),
        tips=TipSpec(tuple(tips.sources), tips.manual_noise_um * UM,
                     ThresholdTipDetector(threshold=tips.threshold, layers=tips.layers,
                                          layer_tolerance=tips.layer_tolerance_um * UM),
                     tips.threshold),
        servo=ServoSpec(scn.robot.gain, scn.robot.tolerance_um * UM),
        refraction=RefractionSpec(scn.refraction.dewarp, scn.refraction.n_tissue))
