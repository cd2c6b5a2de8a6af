"""The rig of a calibration run (seed 001): SHER moves the needle, the OCT takes a volume, the
tip is found in it manually (a simulated annotator) or automatically (``octreg.needle``).

What the pipeline gets from one ``Shot``: the encoder tip in the robot base frame and the tip
found in the volume (oct frame, metres; NaN when the detector finds none). What it does not
get: ``Shot.truth`` (the simulator's exact tip, ``evaluation.true_tip``), used only to evaluate
and to play the annotator (``annotator.click``).

Where the robot goes is planned here too, as the operator does it by watching the live OCT
(``calibration_goals``, ``retracted``): those are motion commands, not measurements, so
planning in the true oct frame gives the pipeline nothing it could use.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from octreg import NeedleNotFoundError, calibration_positions, locate_tip
from sim.calibration.render import CalibCScan, image_at, render_calibration
from sim.calibration.scene import CalibScene, build_calibration_scene, encoder_tip, move_to
from sim.calibration.truth import TipTruth
from sim.frames import apply as _apply

from ..seeds import DOMAINS, streams
from .annotator import click
from .evaluation import true_tip
from .specs import BandSpec, CalibrationSpecs

STREAMS = ("motion", "plan", "annotate", "pick")
STREAM_DOMAIN = DOMAINS["calibration"]    # apart from the registration runs' of one seed
RETRACT = 0.6e-3        # [m] the base position: tip this far outside the field on the entry side


@dataclass(frozen=True)
class Shot:
    """One robot position and its volume. encoder: (3,) tip from the encoders, base frame [m];
    tips: source -> (3,) tip found in the volume, oct frame [m] (NaN: not found); bscan:
    (V, U) uint8 B-scan through the true tip, at W index bscan_w; servo_error: |goal - tip|
    after settling [m] (truth); truth: the exact tip (evaluation)."""

    encoder: np.ndarray
    tips: dict
    bscan: np.ndarray
    bscan_w: int
    servo_error: float
    truth: TipTruth


class CalibRig:
    """The scene of a calibration scenario with its random streams and tip finders; home:
    (3,) world base position of the tip [m] (``retracted``)."""

    def __init__(self, specs: CalibrationSpecs):
        self.specs = specs
        r = specs.rig
        self.scene: CalibScene = build_calibration_scene(
            r.target, r.scene, n_fast=r.grid[0], n_depth=r.grid[1], n_slow=r.grid[2],
            snr_db=r.snr_db)
        self.rng = streams(specs.seed, STREAMS, STREAM_DOMAIN)
        self.voxel = self.scene.scanner.voxel_size
        self.home = retracted(self.scene, specs.band)
        self.volumes = 0

    def _servo(self) -> dict:
        """seed 001's controller settings of the scenario, for ``servo_to``."""
        return {"gain": self.specs.servo.gain, "tolerance": self.specs.servo.tolerance}

    def shoot(self, goal_world: np.ndarray, sources: tuple[str, ...]) -> Shot:
        """Servo the tip to ``goal_world`` (3,) [m], image, and find the tip by each of
        ``sources`` ("manual", "automatic")."""
        cscan, servo = image_at(self.scene, goal_world, self.rng["motion"], **self._servo())
        self.volumes += 1
        truth = true_tip(self.scene, cscan)
        tips = {}
        if "manual" in sources:
            tips["manual"] = click(truth.top_displayed, self.voxel, self.specs.tips.sigma,
                                   self.rng["annotate"])
        if "automatic" in sources:
            try:
                tips["automatic"] = locate_tip(cscan.volume, self.voxel,
                                               self.specs.tips.detector).tip
            except NeedleNotFoundError:
                tips["automatic"] = np.full(3, np.nan)
        w = int(np.clip(round(truth.top_displayed[2] / self.voxel[2]), 0,
                        cscan.volume.shape[2] - 1))
        return Shot(encoder_tip(self.scene, servo), tips,
                    np.ascontiguousarray(cscan.volume[:, :, w].T), w, servo.truth_error, truth)

    def retract(self) -> None:
        """Back to the base position ``home`` (tip outside the field, see ``retracted``)."""
        move_to(self.scene, self.home, self.rng["motion"], **self._servo())

    def image(self) -> CalibCScan:
        """A volume of the scene as it is."""
        self.volumes += 1
        return render_calibration(self.scene, self.rng["motion"])


def working_band(scene: CalibScene, band: BandSpec) -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) corners [m] in the oct frame of the calibration volume of seed 001:
    full U and W (less a margin), in V the band ``band_fraction`` of the depth range above
    the target surface, ending ``clearance`` above it."""
    s, m = scene.scanner, band.margin
    surface = s.surface_depth
    lower = np.array([m, surface - band.band_fraction * s.depth_range, m])
    upper = np.array([s.field[0] - m, surface - band.clearance, s.field[1] - m])
    return lower, upper


def calibration_goals(scene: CalibScene, band: BandSpec,
                      rng: np.random.Generator) -> np.ndarray:
    """(n_points, 3) world goals [m]: points in general position in the working band."""
    lower, upper = working_band(scene, band)
    p = calibration_positions(band.n_points, lower, upper, rng)
    return _apply(scene.T_world_oct, p)


def retracted(scene: CalibScene, band: BandSpec) -> np.ndarray:
    """(3,) world base position: the tip RETRACT before the U = 0 face, at the top of the
    working band and mid W, so the needle (it points toward +U) is out of the volume."""
    lower, _ = working_band(scene, band)
    p = np.array([-RETRACT, lower[1], 0.5 * scene.scanner.field[1]])
    return scene.T_world_oct[:3, :3] @ p + scene.T_world_oct[:3, 3]
