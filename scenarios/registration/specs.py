"""A registration scenario resolved to frozen SI specs, once: the only place where its units are
converted. ``sim`` and ``octreg`` take these specs; the acquisition caches key on them (they
are hashable), so a setting added to the schema reaches every cached product that uses it.

    specs = resolve(load("scenarios/files/registration/model_eye_T1_S1.toml"))
    specs.scene.eye          # sim.eye.EyeSpec of the preset
    specs.pipeline           # octreg.RegistrationConfig, every field set from the scenario
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from octreg import CPDConfig, ICPConfig, RegistrationConfig
from sim.deformation import FRIEDENWALD_K, ShapeWorld, diagnosis_eye, surgery_eye
from sim.eye import EyeSpec, preset
from sim.eye_body import GLOBE_LEVER, GRAM_FORCE, EyeMount, PhysiologicalMotion
from sim.iioct import IioctSpec
from sim.oct import SCANNER_PIVOT_DISTANCE
from sim.robots import REALISTIC_ERRORS, RobotError
from sim.trajectories import SPACINGS

from ..errors import ConfigurationError
from ..seeds import DOMAINS, streams
from .annotator_spec import AnnotatorSpec
from .methods import BUILTIN, MethodSpec, method_spec
from .paths import is_line_path, read_waypoints
from .schema import CpdSection, IcpSection, PipelineSection, Scenario
from .worlds import world_value

UM, MM = 1e-6, 1e-3
EYE_DOMAIN = DOMAINS["eye"]     # the eye's draws apart from the acquisition's streams
PER_UM2 = 1e12          # [m^-2] per µm^-2


@dataclass(frozen=True)
class SceneSpec:
    """The MuJoCo scene: eye geometry, open or closed sky, robot carrying the iiOCT probe."""

    eye: EyeSpec
    closed_sky: bool
    robot: str
    instrument: str = "iioct_probe"
    mount: EyeMount | None = None                 # a mobile eye (sim.eye_body); None: fixed
    rcm_offset: tuple[float, float, float] | None = None   # [m] world; None: at the port


@dataclass(frozen=True)
class TrajectorySpec:
    """The iiOCT path: pattern name (``sim.trajectories``), spacing [m] (and its name S1-S3),
    whether the run subsamples the dense S1 scan or acquires its own, tip speed [m/s], standoff
    [m] from the actual retina along the beam, the smallest standoff allowed, safety_margin
    [m], and a csv path's waypoints ((x, y) [m] pairs in the eye frame; None otherwise)."""

    name: str
    spacing_name: str
    spacing: float
    source: str
    speed: float
    standoff: float
    safety_margin: float
    waypoints: tuple[tuple[float, float], ...] | None = None


@dataclass(frozen=True)
class MotionSpec:
    """How the robot executes the path: "kinematic" or "physics" (MuJoCo), and the robot's
    error (``sim.robots.RobotError``, None: exact)."""

    mode: str
    error: RobotError | None = None
    physio: PhysiologicalMotion | None = None     # heartbeat and breathing; None: still


@dataclass(frozen=True)
class OctSpec:
    """The diagnostic C-scan: A-scans along the fast and slow axes, imaged closed sky or not,
    its lateral field at the fovea [m], its fan pivot's distance in front of the fovea [m],
    how the pipeline gets its lateral voxel size ("nominal" or "fiducials"), whether the
    retina is meshed beyond the central patch, and the signal: (ScannerSpec field, SI value)
    pairs (``sim.oct.spec``)."""

    n_fast: int
    n_slow: int
    eye: EyeSpec | None = None          # the eye at the diagnostic OCT; None: the scene's
    closed_sky: bool = False
    field: float = 10e-3
    pivot: float = SCANNER_PIVOT_DISTANCE
    field_estimate: str = "nominal"
    full_retina: bool = False
    signal: tuple[tuple[str, float | None], ...] = ()


@dataclass(frozen=True)
class EvaluationSpec:
    """The iiOCT cloud of MFME and CD: "dense_grid" or "trajectory"."""

    reference: str


@dataclass(frozen=True)
class RecordingSpec:
    """The recording's view of the scan: at most max_samples samples, mscan_frames M-scan
    steps, every bscan_every-th B-scan."""

    max_samples: int
    mscan_frames: int
    bscan_every: int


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
    method: MethodSpec
    recording: RecordingSpec


def resolve(scn: Scenario) -> RegistrationSpecs:
    """The scenario's specs, SI (schema defaults are the scenario's; fields the schema has no
    key for keep the libraries' own defaults). The eye at surgery is the scene's, the eye at
    the diagnostic OCT the OCT's; both drawn once from the seed's "eye" stream."""
    diagnosis, eye = _eyes(scn)
    return RegistrationSpecs(
        name=scn.name, seed=scn.seed,
        scene=SceneSpec(eye, scn.eye.closed_sky, scn.robot.name, mount=_mount(scn),
                        rcm_offset=_rcm_offset(scn)),
        motion=_motion(scn),
        trajectory=_trajectory(scn),
        iioct=_iioct(scn, eye),
        oct=_oct(scn, None if diagnosis == eye else diagnosis),
        annotator=_annotator(scn),
        pipeline=pipeline_config(scn.pipeline, scn.trajectory.name),
        evaluation=EvaluationSpec(scn.evaluation.reference),
        method=method_spec(scn.pipeline.method, scn.pipeline.params, scn.pipeline.timeout_s),
        recording=RecordingSpec(scn.recording.max_samples, scn.recording.mscan_frames,
                                scn.recording.bscan_every))


def pipeline_config(pipeline: PipelineSection, trajectory: str = "T1") -> RegistrationConfig:
    """The octreg configuration of a scenario's [pipeline] section, SI."""
    builtin = pipeline.method if pipeline.method in BUILTIN else "icp"   # a plugin: unused
    return RegistrationConfig(curvature_correction=pipeline.curvature_correction,
                              curvature_model=pipeline.curvature_model,
                              method=builtin, icp=_icp(pipeline.icp),
                              cpd=_cpd(pipeline.cpd),
                              # a line path surrounds no area: the pipeline's own CD
                              # (the reported one is the reference's, cropped as ever)
                              chamfer_crop=None if is_line_path(trajectory) else "auto")


def _motion(scn: Scenario) -> MotionSpec:
    """The robot's execution mode and error (None: an exact robot) and the eye's
    physiological motion, SI."""
    r = scn.robot
    error = REALISTIC_ERRORS[r.name] if realism(scn, "robot", "error") else None
    if r.encoder_noise_um is not None:
        error = replace(error or RobotError(), tip_noise=r.encoder_noise_um * UM)
    return MotionSpec(realism(scn, "robot", "mode"), error, _physio(scn))


def _mount(scn: Scenario) -> EyeMount | None:
    """The eye's mount when the world or the scenario makes it mobile, or moves it
    (physiological motion): the orbit's forced-duction stiffness (gf per degree at the globe
    surface) in N m/rad, damping = stiffness x the time constant; the trocar closed sky."""
    if not _mobile(scn):
        return None
    e = scn.eye
    # gf/deg at the globe surface -> N m/rad (sim.eye_body.ORBIT_STIFFNESS)
    stiffness = e.orbit_stiffness_gf_per_deg * GRAM_FORCE * GLOBE_LEVER * 180.0 / np.pi
    return EyeMount(stiffness=stiffness, damping=stiffness * e.orbit_time_constant_s,
                    trocar=e.closed_sky and scn.robot.name == "rcm4dof")


def _mobile(scn: Scenario) -> bool:
    """Whether the eye is a body: the world's or the scenario's ``eye.mobile``, or motion."""
    motion = realism(scn, "eye", "heartbeat_um") or realism(scn, "eye", "breathing_um")
    return bool(realism(scn, "eye", "mobile") or motion)


def _physio(scn: Scenario) -> PhysiologicalMotion | None:
    """Heartbeat and breathing of a mobile eye (amplitudes 0: still); None for a fixed eye."""
    if not _mobile(scn):
        return None
    e = scn.eye
    return PhysiologicalMotion(
        heartbeat_amplitude=realism(scn, "eye", "heartbeat_um") * UM,
        heartbeat_rate=e.heartbeat_hz,
        breathing_amplitude=realism(scn, "eye", "breathing_um") * UM,
        breathing_rate=e.breathing_hz)


def _rcm_offset(scn: Scenario) -> tuple[float, float, float] | None:
    """The RCM's displacement from the port [m] (None: in place); only the RCM robot has one."""
    offset = scn.robot.rcm_offset_mm
    if not any(offset):
        return None
    if scn.robot.name != "rcm4dof":
        raise ConfigurationError(f"robot.rcm_offset_mm = {list(offset)}: expected the RCM "
                                 f"robot (robot.name = \"rcm4dof\"), got {scn.robot.name!r}")
    return tuple(float(c) * MM for c in offset)


def realism(scn: Scenario, section: str, key: str):
    """The scenario's ``section.key``, or the world's value where it is unset (None)."""
    value = getattr(getattr(scn, section), key)
    return world_value(scn.world, scn.eye.preset, section, key) if value is None else value


def shape_world(scn: Scenario) -> ShapeWorld:
    """The eye's shape and change between diagnosis and surgery, SI."""
    e = scn.eye
    return ShapeWorld(shape_residual=realism(scn, "eye", "shape_residual_um") * UM,
                      blister_count=realism(scn, "eye", "blister_count"),
                      blister_radius=e.blister_radius_mm * MM,
                      blister_height=e.blister_height_um * UM,
                      blister_shift=realism(scn, "eye", "blister_shift_mm") * MM,
                      blister_height_change=realism(scn, "eye", "blister_height_change"),
                      iop_mmhg=e.iop_mmhg, iop_change_mmhg=realism(scn, "eye", "iop_change_mmhg"),
                      rigidity=np.inf if realism(scn, "eye", "rigid_shell") else FRIEDENWALD_K)


def _eyes(scn: Scenario) -> tuple[EyeSpec, EyeSpec]:
    """(the eye at the diagnostic OCT, the eye at surgery): the preset, shaped and changed as
    the scenario's world says (the preset itself where nothing changes it)."""
    axes = None if scn.eye.semi_axes_mm is None else tuple(a * MM for a in scn.eye.semi_axes_mm)
    return _drawn_eyes(scn.eye.preset, shape_world(scn), scn.seed, axes)


@lru_cache(maxsize=64)
def _drawn_eyes(name: str, world: ShapeWorld, seed: int,
                semi_axes: tuple[float, float, float] | None = None) -> tuple[EyeSpec, EyeSpec]:
    """``_eyes`` of a preset (made ellipsoidal by ``semi_axes`` [m], the fovea at the third)
    in a shape world for a seed, drawn once per process (the runs of a sweep share them)."""
    base = preset(name)
    if semi_axes is not None:
        base = replace(base, semi_axes=semi_axes, radius=semi_axes[2])
    dilates = world.iop_change_mmhg != 0 and np.isfinite(world.rigidity)
    if world.shape_residual == 0 and world.blister_count == 0 and not dilates:
        return base, base
    rng = streams(seed, ("eye",), domain=EYE_DOMAIN)["eye"]
    diagnosis = diagnosis_eye(base, world, rng)
    return diagnosis, surgery_eye(diagnosis, world, rng)


def _oct(scn: Scenario, eye: EyeSpec | None) -> OctSpec:
    closed = realism(scn, "oct", "closed_sky")
    closed = scn.eye.closed_sky if closed is None else closed
    return OctSpec(*scn.oct.grid, eye=eye, closed_sky=closed,
                   field=realism(scn, "oct", "field_mm") * MM,
                   pivot=scn.oct.pivot_mm * MM,
                   field_estimate=realism(scn, "oct", "field_estimate"),
                   full_retina=realism(scn, "oct", "full_retina"), signal=_oct_signal(scn, closed))


def _oct_signal(scn: Scenario, closed: bool) -> tuple[tuple[str, float | None], ...]:
    """The C-scan's signal fields, SI (0 of a resolution or roll-off: off, None); no anterior
    loss open sky."""
    def off_or(value, unit):
        return None if value == 0 else value * unit

    loss = realism(scn, "oct", "anterior_loss_db") if closed else 0.0
    return (("snr_db", realism(scn, "oct", "snr_db")),
            ("axial_resolution", off_or(realism(scn, "oct", "axial_resolution_um"), UM)),
            ("lateral_resolution", off_or(realism(scn, "oct", "lateral_resolution_um"), UM)),
            ("rolloff_6db_depth", off_or(realism(scn, "oct", "rolloff_6db_depth_mm"), MM)),
            ("anterior_loss_db", loss),
            ("vessel_shadow_db", realism(scn, "oct", "vessel_shadow_db")))


def _annotator(scn: Scenario) -> AnnotatorSpec:
    a = scn.annotation
    return AnnotatorSpec(scn.oct.annotation_noise_um * UM,
                         fovea=realism(scn, "annotation", "fovea"),
                         onh=realism(scn, "annotation", "onh"),
                         fiducials=realism(scn, "annotation", "fiducials"),
                         depth_oct=a.depth_oct_um * UM, depth_iioct=a.depth_iioct_um * UM,
                         onh_centre_fraction=a.onh_centre_fraction,
                         onh_rim_fraction=a.onh_rim_fraction, onh_rim_points=a.onh_rim_points,
                         wire_points=a.wire_points, wire_span=a.wire_span_mm * MM,
                         wire_midpoint_fraction=a.wire_midpoint_fraction,
                         landmarks=scn.pipeline.landmarks)


def _trajectory(scn: Scenario) -> TrajectorySpec:
    t = scn.trajectory
    spacing = SPACINGS[t.spacing]
    # seed 000: one A-scan per spacing at the iiOCT rate unless a speed is given
    speed = t.speed_mm_s * MM if t.speed_mm_s else spacing * t.rate_hz
    csv = t.name.endswith(".csv")
    return TrajectorySpec("csv" if csv else t.name, t.spacing, spacing, t.source, speed,
                          t.standoff_mm * MM, t.safety_margin_mm * MM,
                          read_waypoints(t.name) if csv else None)



def _iioct(scn: Scenario, eye: EyeSpec) -> IioctSpec:
    """The fibre in the eye's medium: vitreous closed-sky (with its attenuation), air
    open-sky; the device is calibrated for that medium."""
    n = eye.anterior.n_vitreous if scn.eye.closed_sky else 1.0
    attenuation = realism(scn, "iioct", "vitreous_attenuation_per_m") if scn.eye.closed_sky \
        else 0.0
    waist = realism(scn, "iioct", "beam_waist_um") * UM
    return IioctSpec(distance_noise=scn.iioct.distance_noise_um * UM,
                     rate_hz=scn.trajectory.rate_hz, medium_index=n, assumed_index=n,
                     beam_waist=waist,
                     waist_distance=scn.iioct.waist_distance_mm * MM if waist > 0 else 0.0,
                     attenuation=attenuation,
                     axial_resolution=realism(scn, "iioct", "axial_resolution_um") * UM,
                     speckle=realism(scn, "iioct", "speckle"),
                     noise_model=realism(scn, "iioct", "noise_model"),
                     noise_floor=realism(scn, "iioct", "noise_floor"))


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
