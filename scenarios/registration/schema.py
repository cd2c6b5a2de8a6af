"""Registration scenario files (seed 000): a strict pydantic schema (unknown keys are errors),
units in the key names, converted to SI once by ``scenarios.registration.specs.resolve``.
The field defaults here are the scenario's defaults; ``scenarios.schema.load`` reads a file.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, Field, ValidationInfo, field_validator, model_validator

from sim.deformation import ShapeWorld
from sim.oct import SCANNER_PIVOT_DISTANCE
from sim.trajectories import SAFETY_MARGIN

from ..strict import Name, Seed, Strict, count
from .methods import load_method, valid_names
from .paths import is_line_path, read_waypoints

Positive = Annotated[float, Field(gt=0.0)]
SemiAxis = Annotated[float, Field(ge=5.0, le=20.0)]     # [mm] of a retina, human to porcine


def _loadable(name: str) -> str:
    if not re.fullmatch(METHOD_PATTERN, name):
        raise ValueError(f"expected {valid_names()}, got {name!r}")
    load_method(name)                  # ValueError with the valid choices
    return name


METHOD_PATTERN = r"[A-Za-z_][\w.]*(:[A-Za-z_][\w.]*)?"
# seed 000's pipeline, an entry point of the group eyesim.methods, or package.module:function
MethodName = Annotated[Literal["icp", "cpd"] | Annotated[str, Field(max_length=200)],
                       AfterValidator(_loadable)]


DESIGNS = ("T1", "T2", "T3", "R1")


def _design(name: str) -> str:
    if name not in DESIGNS:
        if not name.endswith(".csv"):
            raise ValueError(f"expected one of {', '.join(DESIGNS)} or a path to a .csv file "
                             f"of waypoints, got {name!r}")
        read_waypoints(name)           # ValueError saying what is wrong with the file
    return name


# seed 000's T1, T2, the shorter designs, or a CSV file of waypoints (sim.trajectories)
Design = Annotated[Literal["T1", "T2", "T3", "R1"] | Annotated[str, Field(max_length=4096)],
                   AfterValidator(_design)]


class EyeSection(Strict):
    """The eye (``sim.eye`` preset) and what makes it imperfect (``sim.deformation``): its
    shape off the sphere, post-mortem detachment blisters, and how it changes between the
    diagnostic OCT and the iiOCT scan (the blisters move, the pressure changes). Keys left
    unset (None) take the world's value (docs/parameters.md)."""

    preset: Literal["model_eye", "porcine"]
    closed_sky: bool = False
    # an ellipsoidal retina: semi-axes along the eye frame's x (nasal), y and z (the visual
    # axis; the fovea's distance from the centre). None: the preset's sphere
    semi_axes_mm: tuple[SemiAxis, SemiAxis, SemiAxis] | None = None
    shape_residual_um: float | None = Field(None, ge=0.0, le=2000.0)   # sphere-fit RMS
    blister_count: count(0, 50) | None = None
    blister_radius_mm: float = Field(round(ShapeWorld().blister_radius / 1e-3, 9), gt=0.0,
                                     le=5.0)
    blister_height_um: float = Field(round(ShapeWorld().blister_height / 1e-6, 9), gt=0.0,
                                     le=2000.0)
    blister_shift_mm: float | None = Field(None, ge=0.0, le=5.0)       # per axis, std
    blister_height_change: float | None = Field(None, ge=0.0, le=3.0)  # log-normal sigma
    iop_mmhg: float = Field(15.0, gt=0.0, le=80.0)                     # at the diagnostic OCT
    iop_change_mmhg: float | None = Field(None, ge=-14.0, le=60.0)     # at surgery
    rigid_shell: bool | None = None       # a phantom: no IOP dilation
    # the eye as a body (sim.eye_body): on a ball joint in its orbit, closed sky tied to the
    # instrument by the trocar at the sclerotomy; False: fixed in the scene unless the motion
    # below moves it. None: the world's
    mobile: bool | None = None
    # the orbit's passive restoring force at the globe surface (forced duction) and its
    # viscous time constant (sources at sim.eye_body)
    orbit_stiffness_gf_per_deg: float = Field(1.0, gt=0.0, le=1e4)
    orbit_time_constant_s: float = Field(0.2, gt=0.0, le=100.0)
    # physiological motion of the eye along its visual axis, peak amplitudes (in_vivo world)
    heartbeat_um: float | None = Field(None, ge=0.0, le=1000.0)
    heartbeat_hz: float = Field(1.2, gt=0.0, le=5.0)
    breathing_um: float | None = Field(None, ge=0.0, le=1000.0)
    breathing_hz: float = Field(0.25, gt=0.0, le=2.0)


class RobotSection(Strict):
    name: Literal["sher", "rcm4dof"]
    # "physics": MuJoCo dynamics under the position servos, at the trajectory's timing;
    # "kinematic": the joints set to IK at the sample times. None: the world's
    mode: Literal["kinematic", "physics"] | None = None
    # the robot class's error (sim.robots.REALISTIC_ERRORS): a nominal kinematic model off the
    # true one by machining and zeroing errors, encoders, compliance under the tool's load,
    # backlash; the rig measures the tip through it. None: the world's
    error: bool | None = None
    # encoder noise std sized at the tip [µm]: each joint alone moves the tip by it at home
    # (sim.robots.error.tip_noise_encoders); None: the robot's own encoders
    encoder_noise_um: float | None = Field(None, ge=0.0, le=1000.0)
    # the RCM robot's remote centre displaced from the sclerotomy, world axes [mm] (a fault:
    # the trocar then turns the eye, which needs a mobile eye and physics)
    rcm_offset_mm: tuple[float, float, float] = Field((0.0, 0.0, 0.0))

    @field_validator("rcm_offset_mm")
    @classmethod
    def _within_the_eye(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if not all(abs(c) <= 5.0 for c in v):
            raise ValueError(f"expected every component within +-5 mm, got {list(v)}")
        return v


class TrajectorySection(Strict):
    """name: seed 000's T1, T2, or the shorter designs (sim.trajectories): T3 (fovea and ONH
    patches with a ring), R1 (random strokes, drawn from the seed), or a CSV file's path
    ("*.csv": x_mm, y_mm waypoints in the eye frame, ``paths.read_waypoints``). Only T1 and T2
    can be subsampled from the dense scan."""

    name: Design
    spacing: Literal["S1", "S2", "S3"]
    source: Literal["subsampled", "acquired"] = "subsampled"
    speed_mm_s: float | None = Field(None, gt=0.0, le=100.0)   # None: spacing x rate
    rate_hz: float = Field(40.0, gt=0.0, le=100000.0)
    # the smallest standoff allowed: the iiOCT probe's end-face radius + the ONH cup and rim
    # + robot repeatability, 0.615 mm (sources at sim.trajectories.SAFETY_MARGIN)
    safety_margin_mm: float = Field(round(SAFETY_MARGIN / 1e-3, 9), ge=0.0, le=10.0)
    standoff_mm: float = Field(3.0, gt=0.0)

    @model_validator(mode="after")
    def _source(self):
        if self.name not in ("T1", "T2") and self.source == "subsampled":
            raise ValueError(f"source: the dense S1 scan holds only T1 and T2; expected source "
                             f"= 'acquired' for {self.name!r}")
        return self

    @field_validator("standoff_mm")
    @classmethod
    def _above_the_margin(cls, v: float, info: ValidationInfo) -> float:
        margin = info.data.get("safety_margin_mm")
        if margin is not None and v < margin:
            raise ValueError(f"expected >= trajectory.safety_margin_mm = {margin} mm (the "
                             f"probe's clearance from the retina)")
        return v


class IioctSection(Strict):
    """The iiOCT fibre (``sim.iioct``). Keys left unset (None) take the world's value
    (docs/parameters.md)."""

    distance_noise_um: float = Field(5.0, ge=0.0, le=1000.0)
    beam_waist_um: float | None = Field(None, ge=0.0, le=1000.0)     # 0: no beam model
    waist_distance_mm: float = Field(3.0, ge=0.0, le=20.0)           # waist in front of the tip
    # intensity attenuation of the vitreous, double pass (closed sky; air: none)
    vitreous_attenuation_per_m: float | None = Field(None, ge=0.0, le=1e5)
    axial_resolution_um: float | None = Field(None, ge=0.0, le=1000.0)  # 0: no coherence PSF
    speckle: bool | None = None
    noise_model: Literal["gaussian", "complex"] | None = None
    noise_floor: float | None = Field(None, ge=0.0, le=10.0)         # rms, relative amplitude


class OctSection(Strict):
    """The diagnostic C-scan. Keys left unset (None) take the world's value
    (``scenarios.registration.worlds``, docs/parameters.md)."""

    grid: tuple[count(8, 4096), count(2, 4096)] = (512, 128)    # fast x slow A-scans
    annotation_noise_um: float = Field(10.0, ge=0.0, le=5000.0)
    closed_sky: bool | None = None           # imaged through cornea and lens
    field_mm: float | None = Field(None, ge=1.0, le=30.0)        # lateral extent at the fovea
    # the fan-scan pivot's distance in front of the fovea, in the eye (closed sky: where the
    # cornea and lens relay it); fitted in the ideal world, docs/notes.md#oct-scanner-pivot
    pivot_mm: float = Field(SCANNER_PIVOT_DISTANCE * 1e3, ge=5.0, le=60.0)
    # the retina meshed out to 65 deg for the C-scan, not the central 12 x 12 mm patch alone
    full_retina: bool | None = None
    # the lateral voxel size the pipeline uses: the device's nominal one, or estimated from
    # the annotated fiducials and their known distances (seed 000)
    field_estimate: Literal["nominal", "fiducials"] | None = None
    # the signal (sim.oct.signal): ILM over the mean noise floor; the point-spread function
    # (0: uncorrelated speckle); the depth of the spectrometer's 6 dB roll-off (0: none); the
    # double-pass loss in cornea, lens and media (closed sky); the shadow under vessels
    snr_db: float | None = Field(None, ge=0.0, le=200.0)
    axial_resolution_um: float | None = Field(None, ge=0.0, le=1000.0)
    lateral_resolution_um: float | None = Field(None, ge=0.0, le=1000.0)
    rolloff_6db_depth_mm: float | None = Field(None, ge=0.0, le=100.0)
    anterior_loss_db: float | None = Field(None, ge=0.0, le=100.0)
    vessel_shadow_db: float | None = Field(None, ge=0.0, le=100.0)


class AnnotationSection(Strict):
    """The simulated annotator's model per landmark (``scenarios.registration.landmarks``;
    spreads and sources in docs/parameters.md). Models left unset take the world's: "gaussian"
    (ideal: truth + N(0, oct.annotation_noise_um), the nearest cloud point) or the realistic
    ones; the parameters below only act in the models that name them."""

    fovea: Literal["gaussian", "pit"] | None = None
    onh: Literal["gaussian", "centre", "boundary"] | None = None
    fiducials: Literal["gaussian", "click", "fitted"] | None = None
    depth_oct_um: float = Field(2.8, gt=0.0, le=1000.0)          # pit floor: OCT axial voxel
    depth_iioct_um: float = Field(12.5, gt=0.0, le=1000.0)       # pit floor: iiOCT pixel
    onh_centre_fraction: float = Field(0.05, ge=0.0, le=1.0)     # centre std / disc diameter
    onh_rim_fraction: float = Field(0.052, ge=0.0, le=1.0)       # margin std / disc radius
    onh_rim_points: count(3, 1000) = 8
    wire_points: count(4, 1000) = 16
    wire_span_mm: float = Field(0.8, gt=0.0, le=10.0)
    wire_midpoint_fraction: float = Field(0.02, ge=0.0, le=1.0)  # along-wire std / length


class IcpSection(Strict):
    max_distance_um: float = Field(20.0, gt=0.0, le=10000.0)
    max_iterations: count(1, 10000) = 100
    relative_rmse: float = Field(1e-6, gt=0.0, lt=1.0)
    # the schedule starts here and halves to max_distance (docs/notes.md#icp-coarse-schedule)
    coarse_distance_um: float | None = Field(80.0, gt=0.0, le=10000.0)
    # target normals from this many neighbours: 10 keep the pit and the ONH on sparse clouds
    # (docs/notes.md#normals-on-sparse-clouds)
    normal_neighbours: count(3, 1000) = 10
    max_source_points: count(10, 10_000_000) = 10000
    # too few correspondences: keep the pose reached (and say so) or fail the run
    on_failure: Literal["keep", "raise"] = "keep"


class CpdSection(Strict):
    """Seed 000's CPD, alpha read per µm² and beta 2 µm (the reading under which all three
    findings of its Fig. 8 appear, docs/notes.md#cpd-units). A list [x, y, z] weights each
    axis (the lateral-penalised variant)."""

    alpha_per_um2: Positive | tuple[Positive, Positive, Positive] = 0.0003
    beta_um: float = Field(2.0, gt=0.0, le=1e5)
    w: float = Field(0.0, ge=0.0, lt=1.0)
    spacing_um: float = Field(300.0, ge=10.0, le=10000.0)
    max_iterations: count(1, 10000) = 100


class PipelineSection(Strict):
    """method: seed 000's pipeline ("icp", "cpd") or a plugin (``methods``), called with
    ``params``; every method fails the run past ``timeout_s``. A plugin gets the clouds raw
    (no CC) with the landmarks of ``landmarks``."""

    curvature_correction: bool = True
    # the eq. 3 model: seed 000's sphere, or the ellipsoid it proposes (octreg.ellipsoid)
    curvature_model: Literal["sphere", "ellipsoid"] = "sphere"
    # fovea and ONH of the initial alignment: annotated, or found in each cloud
    # (octreg.detect_landmarks; porcine: the central wire stands in for the fovea)
    landmarks: Literal["annotated", "auto"] = "annotated"
    method: MethodName = "icp"
    params: dict[str, Any] = {}
    timeout_s: float = Field(600.0, gt=0.0, le=86400.0)
    icp: IcpSection = IcpSection()
    cpd: CpdSection = CpdSection()

    @model_validator(mode="after")
    def _params_for_a_plugin(self):
        if self.params and self.method in ("icp", "cpd"):
            raise ValueError(f"params: a plugin method's parameters, but method is the built-in "
                             f"{self.method!r} (set its keys under pipeline.{self.method}); got "
                             f"{sorted(self.params)}")
        return self


class EvaluationSection(Strict):
    """Which iiOCT cloud the iiOCT side of MFME and CD (fiducials, Chamfer target) comes from.

    "dense_grid" (seed 000): the dense 10 x 10 mm S1 grid scan of the same rig and eye, which
    seed 000 records and derives every trajectory from, "ensuring highly resolved fiducial
    markers for all robot trajectories and enhancing comparability". A sparse or patchy
    trajectory is then judged by how well it registers, not by how sparsely it samples: seed
    000's T2 CD without CC equals T1's (the same crop), and its T2 S3 CD with CC, 53.3 µm, is
    below the ~70 µm that the 300 µm grid spacing alone would give under eq. 8 against the
    run's own cloud. "trajectory": the run's own iiOCT cloud (the registration target).
    """

    reference: Literal["dense_grid", "trajectory"] = "dense_grid"


class RecordingSection(Strict):
    """What a Rerun recording (``--rerun save|spawn``) shows of the scan over time: at most
    ``max_samples`` samples of the robot's motion (evenly spread; the data are never
    decimated), the M-scan in ``mscan_frames`` steps, every ``bscan_every``-th B-scan."""

    max_samples: count(2, 10_000_000) = 50_000
    mscan_frames: count(1, 100_000) = 100
    bscan_every: count(1, 4096) = 2           # every k-th B-scan of the C-scan


class Scenario(Strict):
    """One registration run (seed 000)."""

    name: Name
    kind: Literal["registration"] = "registration"
    seed: Seed = 0
    # every realism key left unset takes this world's value (docs/parameters.md)
    world: Literal["realistic", "ideal", "in_vivo"] = "realistic"
    eye: EyeSection
    robot: RobotSection
    trajectory: TrajectorySection
    iioct: IioctSection = IioctSection()
    oct: OctSection = OctSection()
    annotation: AnnotationSection = AnnotationSection()
    pipeline: PipelineSection = PipelineSection()
    evaluation: EvaluationSection = EvaluationSection()
    recording: RecordingSection = RecordingSection()

    @model_validator(mode="after")
    def _line_paths_need_the_dense_reference(self):
        name = self.trajectory.name
        if self.evaluation.reference == "trajectory" and is_line_path(name):
            raise ValueError(f"evaluation.reference: a line path ({name!r}) surrounds no area "
                             f"about the fovea to crop the CD and its floor in; expected "
                             f"'dense_grid' for it")
        return self
