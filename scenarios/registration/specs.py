"""A registration scenario resolved to frozen SI specs, once: the only place where its units are
converted. ``sim`` and ``octreg`` take these specs; the acquisition caches key on them (they
are hashable), so a setting added to the schema reaches every cached product that uses it.

    specs = resolve(load("scenarios/files/registration/model_eye_T1_S1.toml"))
    specs.scene.eye          # sim.eye.EyeSpec of the preset
    specs.pipeline           # octreg.RegistrationConfig, every field set from the scenario
"""

from __future__ import annotations

from dataclasses import dataclass

from octreg import CPDConfig, ICPConfig, RegistrationConfig
from sim.eye import EyeSpec, preset
from sim.iioct import IioctSpec
from sim.trajectories import SPACINGS

from .schema import CpdSection, IcpSection, PipelineSection, Scenario

UM, MM = 1e-6, 1e-3
PER_UM2 = 1e12          # [m^-2] per µm^-2


@dataclass(frozen=True)
class SceneSpec:
    """The MuJoCo scene: eye geometry, open or closed sky, robot carrying the iiOCT probe."""

    eye: EyeSpec
    closed_sky: bool
    robot: str
    instrument: str = "iioct_probe"


@dataclass(frozen=True)
class TrajectorySpec:
    """The iiOCT path: pattern name (T1/T2), spacing [m] (and its name S1-S3), whether the run
    subsamples the dense S1 scan or acquires its own, tip speed [m/s], standoff [m] from the
    actual retina along the beam, and the smallest standoff allowed, safety_margin [m]."""

    name: str
    spacing_name: str
    spacing: float
    source: str
    speed: float
    standoff: float
    safety_margin: float


@dataclass(frozen=True)
class MotionSpec:
    """How the robot executes the path: "kinematic" or "physics" (MuJoCo)."""

    mode: str


@dataclass(frozen=True)
class OctSpec:
    """The diagnostic C-scan: A-scans along the fast and slow axes."""

    n_fast: int
    n_slow: int


@dataclass(frozen=True)
class AnnotatorSpec:
    """The simulated annotator: Gaussian error per axis [m] of every picked landmark."""

    sigma: float


@dataclass(frozen=True)
class EvaluationSpec:
    """The iiOCT cloud of MFME and CD: "dense_grid" or "trajectory"."""

    reference: str


@dataclass(frozen=True)
class RegistrationSpecs:
    """Everything one registration run is made of, SI."""

    name: str
    seed: int
    scene: SceneSpec
    motion: MotionSpec
    trajectory: TrajectorySpec
    iioct: IioctSpec
    oct: OctSpec
    annotator: AnnotatorSpec
    pipeline: RegistrationConfig
    evaluation: EvaluationSpec


def resolve(scn: Scenario) -> RegistrationSpecs:
    """The scenario's specs, SI (schema defaults are the scenario's; fields the schema has no
    key for keep the libraries' own defaults)."""
    eye = preset(scn.eye.preset)
    return RegistrationSpecs(
        name=scn.name, seed=scn.seed,
        scene=SceneSpec(eye, scn.eye.closed_sky, scn.robot.name),
        motion=MotionSpec(scn.robot.mode),
        trajectory=_trajectory(scn),
        iioct=_iioct(scn, eye),
        oct=OctSpec(*scn.oct.grid),
        annotator=AnnotatorSpec(scn.oct.annotation_noise_um * UM),
        pipeline=pipeline_config(scn.pipeline),
        evaluation=EvaluationSpec(scn.evaluation.reference))


def pipeline_config(pipeline: PipelineSection) -> RegistrationConfig:
    """The octreg configuration of a scenario's [pipeline] section, SI."""
    return RegistrationConfig(curvature_correction=pipeline.curvature_correction,
                              method=pipeline.method, icp=_icp(pipeline.icp),
                              cpd=_cpd(pipeline.cpd), chamfer_crop="auto")


def _trajectory(scn: Scenario) -> TrajectorySpec:
    t = scn.trajectory
    spacing = SPACINGS[t.spacing]
    # seed 000: one A-scan per spacing at the iiOCT rate unless a speed is given
    speed = t.speed_mm_s * MM if t.speed_mm_s else spacing * t.rate_hz
    return TrajectorySpec(t.name, t.spacing, spacing, t.source, speed, t.standoff_mm * MM,
                          t.safety_margin_mm * MM)


def _iioct(scn: Scenario, eye: EyeSpec) -> IioctSpec:
    """The fibre in the eye's medium: vitreous closed-sky, air open-sky; the device is
    calibrated for that medium."""
    n = eye.anterior.n_vitreous if scn.eye.closed_sky else 1.0
    return IioctSpec(distance_noise=scn.iioct.distance_noise_um * UM,
                     rate_hz=scn.trajectory.rate_hz, medium_index=n, assumed_index=n)


def _icp(icp: IcpSection) -> ICPConfig:
    coarse = None if icp.coarse_distance_um is None else icp.coarse_distance_um * UM
    return ICPConfig(max_distance=icp.max_distance_um * UM, max_iterations=icp.max_iterations,
                     relative_rmse=icp.relative_rmse, coarse_distance=coarse,
                     max_source_points=icp.max_source_points, on_failure=icp.on_failure,
                     normal_neighbours=icp.normal_neighbours)


def _cpd(cpd: CpdSection) -> CPDConfig:
    alpha = cpd.alpha_per_um2           # µm^-2 -> m^-2 (alpha sigma^2 is dimensionless)
    alpha = alpha * PER_UM2 if isinstance(alpha, float) else tuple(a * PER_UM2 for a in alpha)
    return CPDConfig(alpha=alpha, beta=cpd.beta_um * UM, w=cpd.w, spacing=cpd.spacing_um * UM,
                     max_iterations=cpd.max_iterations)
