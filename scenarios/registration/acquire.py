"""Simulated acquisitions for a registration scenario, cached so that a sweep makes each scene,
OCT volume and dense iiOCT scan once (the dense T1 S1 grid also serves as every run's
evaluation reference).

Every random draw comes from one stream per purpose, spawned from the scenario seed, so a run
gives the same figures alone or inside a sweep: the dense S1 scan that S2 and S3 subsample is
the same scan either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from octreg import cscan_surface, iioct_points, mscan_distances, to_zup
from sim.eye import preset
from sim.iioct import IioctSpec
from sim.oct import SURFACE_THRESHOLD, CScan, render_cscan, scanner_for_eye
from sim.scan import IioctScan, scan
from sim.scene import Scene, build_scene
from sim.trajectories import SPACINGS, pattern, subsample, subsample_mask

from ..seeds import streams
from .schema import Scenario

@dataclass(frozen=True)
class IioctCloud:
    """The iiOCT target as the rig has it: points (N, 3) [m] (eq. 1 from measured poses and
    segmented distances); scan: the records behind them (truth inside)."""

    points: np.ndarray
    scan: IioctScan
    valid: np.ndarray


@dataclass(frozen=True)
class OctCloud:
    """The OCT source: z-up surface points (N, 3) [m] segmented from the volume; cscan (truth
    inside)."""

    points: np.ndarray
    cscan: CScan


class Acquirer:
    """Makes and caches scenes, C-scans and iiOCT scans of scenarios."""

    def __init__(self):
        self._scenes, self._octs, self._scans = {}, {}, {}

    def scene(self, scn: Scenario) -> Scene:
        key = (scn.eye.preset, scn.eye.closed_sky, scn.robot.name)
        if key not in self._scenes:
            self._scenes[key] = build_scene(preset(scn.eye.preset), scn.robot.name,
                                            "iioct_probe", closed_sky=scn.eye.closed_sky)
        return self._scenes[key]

    def oct(self, scn: Scenario) -> OctCloud:
        """The segmented OCT source of the scenario's eye (rendered and segmented once)."""
        key = (scn.eye.preset, scn.eye.closed_sky, scn.oct.grid, scn.seed)
        if key not in self._octs:
            cscan = _render(self.scene(scn), scn, streams(scn.seed)["oct"])
            pts = to_zup(cscan_surface(cscan.volume, cscan.voxel_size, SURFACE_THRESHOLD))
            self._octs[key] = OctCloud(pts, cscan)
        return self._octs[key]

    def iioct(self, scn: Scenario) -> tuple[IioctCloud, float]:
        """The target cloud and its acquisition time [s] at the scenario's speed and rate."""
        t = scn.trajectory
        spacing = SPACINGS[t.spacing]
        speed = t.speed_mm_s * 1e-3 if t.speed_mm_s else spacing * t.rate_hz
        scene = self.scene(scn)
        if t.source == "subsampled":
            dense = pattern(t.name, SPACINGS["S1"], scene.eye.onh)
            full = self._scan(scn, dense)
            chosen = full if t.spacing == "S1" else full.select(subsample_mask(dense, spacing)[0])
            seconds = subsample(dense, spacing).acquisition_time(speed)
        else:
            p = pattern(t.name, spacing, scene.eye.onh)
            chosen, seconds = self._scan(scn, p), p.acquisition_time(speed)
        return _cloud(chosen), seconds

    def dense_grid(self, scn: Scenario) -> IioctCloud:
        """The dense T1 scan at S1 (10 x 10 mm, 50 µm) with the scenario's rig and eye, which
        seed 000 derives every trajectory from: the evaluation reference. For a T1 S1 run it is
        the run's own scan."""
        return _cloud(self._scan(scn, pattern("T1", SPACINGS["S1"], self.scene(scn).eye.onh)))

    def _scan(self, scn: Scenario, p) -> IioctScan:
        key = (scn.eye.preset, scn.eye.closed_sky, scn.robot.name, scn.robot.mode, p.name,
               p.spacing, scn.trajectory.rate_hz, scn.trajectory.standoff_mm,
               scn.iioct.distance_noise_um, scn.seed)
        if key not in self._scans:
            spec = IioctSpec(distance_noise=scn.iioct.distance_noise_um * 1e-6,
                             rate_hz=scn.trajectory.rate_hz,
                             medium_index=1.336 if scn.eye.closed_sky else 1.0,
                             assumed_index=1.336 if scn.eye.closed_sky else 1.0)
            self._scans[key] = scan(self.scene(scn), p, streams(scn.seed)["iioct"],
                                    mode=scn.robot.mode, rate=scn.trajectory.rate_hz,
                                    standoff=scn.trajectory.standoff_mm * 1e-3, spec=spec)
        return self._scans[key]


def _cloud(s: IioctScan) -> IioctCloud:
    spec = s.mscan.spec
    d = mscan_distances(s.mscan.mscan, spec.pixel_size, spec.threshold)
    ok = np.isfinite(d)
    return IioctCloud(iioct_points(s.motion.positions[ok], s.motion.directions[ok], d[ok]), s, ok)


def _render(scene: Scene, scn: Scenario, rng: np.random.Generator) -> CScan:
    """The C-scan, the scanner turned by a random angle about the visual axis (the OCT image
    frame's pose in the robot frame is unknown to the pipeline)."""
    T = scene.T_world_eye.copy()
    T[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    scanner = scanner_for_eye(scene.eye, scn.eye.closed_sky, T, n_fast=scn.oct.grid[0],
                              n_slow=scn.oct.grid[1])
    anterior = scene.eye.anterior if scn.eye.closed_sky else None
    return render_cscan((scene.model, scene.data), scanner, rng, anterior=anterior)
