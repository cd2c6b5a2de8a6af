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
from sim.eye_body import EyeMotion
from sim.eye_model import eye_truth
from sim.oct import SURFACE_THRESHOLD, CScan, render_cscan, scanner_for_eye
from sim.scan import IioctScan, scan
from sim.scene import Scene, build_eye_scene, build_scene, world_truth
from sim.trajectories import SPACINGS, pattern, subsample, subsample_mask

from ..seeds import streams
from .specs import RegistrationSpecs

STREAMS = ("iioct", "oct", "annotate_iioct", "annotate_oct", "robot", "physio", "trajectory")

@dataclass(frozen=True)
class IioctCloud:
    """The iiOCT target as the rig has it: points (N, 3) [m] (eq. 1 from measured poses and
    segmented distances); scan: the records behind them (truth inside)."""

    points: np.ndarray
    scan: IioctScan
    valid: np.ndarray


@dataclass(frozen=True)
class OctCloud:
    """The OCT source: z-up surface points (N, 3) [m] segmented from the volume at the
    device's voxel size; pixels (N, 3) int, their (u, v, w) voxels; cscan (truth inside)."""

    points: np.ndarray
    cscan: CScan
    pixels: np.ndarray


class Acquirer:
    """Makes and caches scenes, C-scans and iiOCT scans, each keyed by the resolved specs it
    is made from (``RegistrationSpecs`` parts and the seed)."""

    def __init__(self):
        self._scenes, self._octs, self._scans, self._memo = {}, {}, {}, {}

    def memo(self, key, make):
        """``make()`` once per hashable ``key`` (products derived from the cached ones, e.g. the
        OCT's annotations, which every run of the same OCT shares)."""
        if key not in self._memo:
            self._memo[key] = make()
        return self._memo[key]

    def scene(self, specs: RegistrationSpecs) -> Scene:
        s = specs.scene
        if s not in self._scenes:
            self._scenes[s] = build_scene(s.eye, s.robot, s.instrument, closed_sky=s.closed_sky,
                                          mount=s.mount, rcm_offset=s.rcm_offset)
        return self._scenes[s]

    def oct_truth(self, specs: RegistrationSpecs):
        """The EyeTruth (world) of the eye at the diagnostic OCT: the scene's unless the eye
        changed before surgery."""
        scene = self.scene(specs)
        if specs.oct.eye is None:
            return scene.truth
        return world_truth(eye_truth(specs.oct.eye), scene.T_world_eye)

    def oct(self, specs: RegistrationSpecs) -> OctCloud:
        """The segmented OCT source of the scenario's eye (rendered and segmented once)."""
        key = (specs.scene, specs.oct, specs.seed)
        if key not in self._octs:
            cscan = _render(self.scene(specs), specs, streams(specs.seed, STREAMS)["oct"])
            pixels = cscan_surface(cscan.volume, np.ones(3), SURFACE_THRESHOLD)  # (u, v, w)
            pts = to_zup(pixels * cscan.voxel_size)
            self._octs[key] = OctCloud(pts, cscan, pixels.astype(int))
        return self._octs[key]

    def iioct(self, specs: RegistrationSpecs) -> tuple[IioctCloud, float]:
        """The target cloud and its acquisition time [s] at the trajectory's speed."""
        t = specs.trajectory
        onh = specs.scene.eye.onh
        if t.source == "subsampled":
            dense = pattern(t.name, SPACINGS["S1"], onh)
            full = self._scan(specs, dense)
            chosen = full if t.spacing_name == "S1" else \
                full.select(subsample_mask(dense, t.spacing)[0])
            seconds = subsample(dense, t.spacing).acquisition_time(t.speed)
        else:
            p = pattern(t.name, t.spacing, onh, rng=streams(specs.seed, STREAMS)["trajectory"],
                        waypoints=t.waypoints)
            chosen, seconds = self._scan(specs, p), p.acquisition_time(t.speed)
        return _cloud(chosen), seconds

    def dense_grid(self, specs: RegistrationSpecs) -> IioctCloud:
        """The dense T1 scan at S1 (10 x 10 mm, 50 µm) with the scenario's rig and eye, which
        seed 000 derives every trajectory from: the evaluation reference. For a T1 S1 run it is
        the run's own scan."""
        return _cloud(self._scan(specs, pattern("T1", SPACINGS["S1"], specs.scene.eye.onh)))

    def _scan(self, specs: RegistrationSpecs, p) -> IioctScan:
        t = specs.trajectory
        key = (specs.scene, specs.motion, specs.iioct, t.standoff, t.safety_margin, p.name,
               p.spacing, p.xy.tobytes(), specs.seed)
        if key not in self._scans:
            scene, rngs = self.scene(specs), streams(specs.seed, STREAMS)
            drawn = draw_robot_error(specs.motion.error, scene.rig, rngs["robot"])
            self._scans[key] = scan(scene, p, rngs["iioct"], mode=specs.motion.mode,
                                    rate=specs.iioct.rate_hz, standoff=t.standoff,
                                    spec=specs.iioct, safety_margin=t.safety_margin,
                                    robot_error=drawn,
                                    eye_motion=eye_motion(scene, specs, rngs["physio"]))
        return self._scans[key]


def draw_robot_error(error, rig, rng: np.random.Generator):
    """The robot's error drawn for ``rig`` (``sim.robots.RobotError.draw``), None for an exact
    robot; a fresh stream per scan from the same seed: the same robot in every scan."""
    return None if error is None else error.draw(rig, rng)


def eye_motion(scene: Scene, specs: RegistrationSpecs, rng: np.random.Generator):
    """What moves the scene's mobile eye during a scan (``sim.eye_body.EyeMotion``): the
    physiological motion at phases drawn from rng (the same in every scan of the seed); None
    for a fixed eye."""
    if scene.mobile is None:
        return None
    physio = specs.motion.physio
    phases = (0.0, 0.0) if physio is None else tuple(physio.draw_phases(rng))
    return EyeMotion(scene.mobile, physio, phases)


def _cloud(s: IioctScan) -> IioctCloud:
    spec = s.mscan.spec
    d = mscan_distances(s.mscan.mscan, spec.pixel_size, spec.threshold)
    ok = np.isfinite(d)
    return IioctCloud(iioct_points(s.motion.positions[ok], s.motion.directions[ok], d[ok]), s, ok)


def _render(scene: Scene, specs: RegistrationSpecs, rng: np.random.Generator) -> CScan:
    """The C-scan of the eye alone (the diagnostic OCT is taken before surgery, closed sky or
    not as ``specs.oct`` says), the scanner turned by a random angle about the visual axis (the
    OCT image frame's pose in the robot frame is unknown to the pipeline)."""
    T = scene.T_world_eye.copy()
    T[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", rng.uniform(-np.pi, np.pi)).as_matrix()
    o = specs.oct
    spec = scene.eye if o.eye is None else o.eye              # the eye at the diagnostic OCT
    eye = build_eye_scene(spec, o.closed_sky, scene.T_world_eye, o.full_retina)
    scanner = scanner_for_eye(spec, o.closed_sky, T, pivot_distance=o.pivot, n_fast=o.n_fast,
                              n_slow=o.n_slow, field=(o.field, o.field), **dict(o.signal))
    anterior = spec.anterior if o.closed_sky else None
    return render_cscan(eye, scanner, rng, anterior=anterior, eye=spec,
                        T_world_eye=scene.T_world_eye)
