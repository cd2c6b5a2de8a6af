"""The whole seed-000 pipeline: sphere fits -> curvature correction -> initial alignment -> ICP
(or nonrigid CPD).

    source (diagnostic OCT cloud, z-up frame)      target (iiOCT cloud, robot frame)
      1. fit the OCT and iiOCT spheres (eq. 2)
      2. curvature correction, optional (eq. 3)
      3. initial alignment on fovea and ONH (eqs. 4–5)
      4. point-to-plane ICP (eq. 6), or method "cpd": nonrigid CPD of the aligned cloud
         downsampled to 300 µm, its displacements carried to every point by their 4 nearest
         downsampled points (seed 000's alternative to CC)
      5. MFME on annotated fiducials (eq. 7), cylinder-cropped Chamfer distance (eq. 8)

Inputs are what a real rig has: two clouds, their landmarks and fiducials as annotated in each
modality. Nothing here sees the simulator's ground truth.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .alignment import initial_alignment
from .cpd import CPDConfig, NonrigidResult, cpd_nonrigid, transfer_displacements, voxel_downsample
from .curvature import correct_curvature
from .curvature_ellipsoid import EllipsoidMap, ellipsoid_map
from .ellipsoid import fit_ellipsoid
from .errors import ConfigurationError, InvalidCloudError
from .icp import ICPConfig, RegistrationResult, icp_point_to_plane
from .landmarks import Landmarks
from .metrics import chamfer_distance, check_crop_radius, mfme
from .sphere import Sphere, fit_sphere
from .validation import as_choice, as_points, transform_points


@dataclass(frozen=True)
class SurfaceCloud:
    """A retina cloud with its annotations: points (N, 3) [m], landmarks, fiducials (K, 3) [m]
    as located in this modality (or None)."""

    points: np.ndarray
    landmarks: Landmarks
    fiducials: np.ndarray | None = None

    def __post_init__(self):
        object.__setattr__(self, "points", as_points(self.points, "SurfaceCloud.points", 10))
        if not isinstance(self.landmarks, Landmarks):
            raise InvalidCloudError(f"SurfaceCloud.landmarks: expected Landmarks, got "
                                    f"{self.landmarks!r}")
        if self.fiducials is not None:
            object.__setattr__(self, "fiducials",
                               as_points(self.fiducials, "SurfaceCloud.fiducials"))


METHODS = ("icp", "cpd")
CURVATURE_MODELS = ("sphere", "ellipsoid")


@dataclass(frozen=True)
class RegistrationConfig:
    """curvature_correction: run eq. 3; curvature_model: its "sphere" (seed 000) or the
    "ellipsoid" it proposes (``curvature_ellipsoid``); method: "icp" or "cpd" for step 4;
    chamfer_crop: None, a radius [m] or "auto"; icp, cpd: the settings of step 4 (library
    defaults in ``ICPConfig``, ``CPDConfig``)."""

    curvature_correction: bool = True
    icp: ICPConfig = field(default_factory=ICPConfig)
    chamfer_crop: str | float | None = "auto"
    method: str = "icp"
    cpd: CPDConfig = field(default_factory=CPDConfig)
    curvature_model: str = "sphere"

    def __post_init__(self):
        as_choice(self.method, "method", METHODS)
        as_choice(self.curvature_model, "curvature_model", CURVATURE_MODELS)
        if not isinstance(self.curvature_correction, (bool, np.bool_)):
            raise ConfigurationError(f"curvature_correction: expected True or False, got "
                                     f"{self.curvature_correction!r}")
        for name, kind in (("icp", ICPConfig), ("cpd", CPDConfig)):
            if not isinstance(getattr(self, name), kind):
                raise ConfigurationError(f"{name}: expected an octreg.{kind.__name__}, got "
                                         f"{getattr(self, name)!r}")
        check_crop_radius(self.chamfer_crop)


@dataclass(frozen=True)
class NonrigidMap:
    """The CPD deformation as applied: nodes (K, 3) [m] (the downsampled aligned cloud, target
    frame), displacement (K, 3) [m], neighbours k of the transfer."""

    nodes: np.ndarray
    displacement: np.ndarray
    neighbours: int

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return transfer_displacements(points, self.nodes, self.displacement, self.neighbours)


@dataclass(frozen=True)
class CurvatureMap:
    """The eq. 3 deformation as applied: OCT sphere, target radius [m], fovea (3,) [m]."""

    sphere: Sphere
    target_radius: float
    fovea: np.ndarray

    def __call__(self, points: np.ndarray) -> np.ndarray:
        return correct_curvature(points, self.sphere, self.target_radius, self.fovea)


@dataclass(frozen=True)
class PipelineResult:
    """Everything the pipeline made. Clouds are (N, 3) [m]: ``raw`` (source as given),
    ``corrected`` (after CC; = raw without CC), ``aligned`` (after the initial alignment, target
    frame), ``registered`` (after ICP or CPD, target frame). T_target_source (4, 4) maps
    ``corrected`` points into the target frame; ``map_points`` applies CC, T_target_source and
    (CPD) the nonrigid displacements. With method "cpd", ``icp`` is None, T_target_source the
    initial alignment, ``cpd`` the CPD run and ``nonrigid`` its deformation. ``method``: the
    method's name; a plugin method (``octreg.methods.register_with``) that returned a mapping
    leaves it in ``mapping`` (T_target_source the identity)."""

    config: RegistrationConfig
    sphere_source: Sphere
    sphere_target: Sphere
    sphere_corrected: Sphere
    curvature_map: CurvatureMap | EllipsoidMap | None
    raw: np.ndarray
    corrected: np.ndarray
    aligned: np.ndarray
    registered: np.ndarray
    T_init: np.ndarray
    T_target_source: np.ndarray
    icp: RegistrationResult | None
    landmarks_registered: Landmarks
    fiducials_registered: np.ndarray | None
    mfme: float | None
    chamfer: float
    timings_s: dict
    cpd: NonrigidResult | None = None
    nonrigid: NonrigidMap | None = None
    method: str = "icp"
    mapping: Callable[[np.ndarray], np.ndarray] | None = None

    def map_points(self, points) -> np.ndarray:
        """Source-frame points (N, 3) [m] -> target frame, through CC (if on), the pose and
        (CPD) the nonrigid displacements; for a plugin method, through its ``mapping`` (or its
        pose)."""
        p = as_points(points, "map_points")
        if self.mapping is not None:
            return self.mapping(p)
        if self.curvature_map is not None:
            p = self.curvature_map(p)
        return _moved(p, self.T_target_source, self.nonrigid)


class _Clock:
    """Wall time per named stage [s]."""

    def __init__(self):
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = now - self._t
        self._t = now


def register(source: SurfaceCloud, target: SurfaceCloud,
             config: RegistrationConfig | None = None) -> PipelineResult:
    """Register the OCT ``source`` onto the iiOCT ``target`` (seed 000, Fig. 1); config None:
    ``RegistrationConfig()``."""
    config = _checked_inputs(source, target, config)
    clock = _Clock()
    # 1. sphere fits (eq. 2)
    sphere_src, sphere_tgt = fit_sphere(source.points), fit_sphere(target.points)
    clock.lap("sphere_fit")
    # 2. curvature correction (eq. 3): landmarks and fiducials move with the cloud
    cmap = _curvature_map(config, source, target, sphere_src, sphere_tgt)
    corrected, extra = _deform(cmap, source)
    sphere_cc = fit_sphere(corrected) if cmap is not None else sphere_src
    clock.lap("curvature_correction")
    # 3. initial alignment (eqs. 4–5)
    lm_cc = Landmarks.from_array(extra[:2])
    T_init = initial_alignment(corrected, lm_cc, target.landmarks, sphere_cc, sphere_tgt)
    clock.lap("initial_alignment")
    # 4. fine registration: ICP (eq. 6) or nonrigid CPD
    aligned = transform_points(T_init, corrected)
    icp = cpd = nonrigid = None
    if config.method == "icp":
        icp = icp_point_to_plane(corrected, target.points, T_init=T_init, **vars(config.icp))
        T, deform = icp.T, None
    else:
        cpd, nonrigid = _cpd(aligned, target.points, config.cpd)
        T, deform = T_init, nonrigid
    clock.lap(config.method)
    # 5. metrics (eqs. 7–8); cloud, landmarks and fiducials moved in one pass
    moved = _moved(np.vstack([corrected, extra]), T, deform)
    m = judged(moved, len(corrected), source.fiducials is not None, target,
               config.chamfer_crop)
    clock.lap("metrics")
    return PipelineResult(
        config=config, sphere_source=sphere_src, sphere_target=sphere_tgt,
        sphere_corrected=sphere_cc, curvature_map=cmap, raw=source.points, corrected=corrected,
        aligned=aligned, registered=m.registered, T_init=T_init, T_target_source=T, icp=icp,
        landmarks_registered=m.landmarks, fiducials_registered=m.fiducials, mfme=m.mfme,
        chamfer=m.chamfer, timings_s=clock.times, cpd=cpd, nonrigid=nonrigid,
        method=config.method)


@dataclass(frozen=True)
class Judged:
    """A registration's outcome in the target frame: registered cloud (N, 3), landmarks,
    fiducials (K, 3) or None [m]; MFME (eq. 7, None without fiducials) and CD (eq. 8) [m]."""

    registered: np.ndarray
    landmarks: Landmarks
    fiducials: np.ndarray | None
    mfme: float | None
    chamfer: float


def judged(moved: np.ndarray, n: int, has_fiducials: bool, target: SurfaceCloud,
           chamfer_crop) -> Judged:
    """Step 5 on ``moved``: the n registered cloud points, then fovea, ONH and the fiducials
    (if ``has_fiducials``), (n + 2 + K, 3) [m] in the target frame."""
    registered, extra = moved[:n], moved[n:]
    fid = extra[2:] if has_fiducials else None
    error = (mfme(fid, target.fiducials)
             if fid is not None and target.fiducials is not None else None)
    cd = chamfer_distance(registered, target.points, chamfer_crop,
                          axis_xy=target.landmarks.fovea[:2])
    return Judged(registered, Landmarks.from_array(extra[:2]), fid, error, cd)


def _curvature_map(config: RegistrationConfig, source: SurfaceCloud, target: SurfaceCloud,
                   sphere_src: Sphere, sphere_tgt: Sphere):
    """Step 2's map: eq. 3 on the fitted spheres, on fitted ellipsoids, or None (no CC)."""
    if not config.curvature_correction:
        return None
    if config.curvature_model == "sphere":
        return CurvatureMap(sphere_src, sphere_tgt.radius, source.landmarks.fovea)
    return ellipsoid_map(fit_ellipsoid(source.points), fit_ellipsoid(target.points),
                         source.landmarks, target.landmarks, origin_src=sphere_src.center,
                         origin_tgt=sphere_tgt.center)


def _checked_inputs(source, target, config) -> RegistrationConfig:
    """The config to use, after checking the argument types of ``register``."""
    for name, cloud in (("source", source), ("target", target)):
        if not isinstance(cloud, SurfaceCloud):
            raise InvalidCloudError(f"register {name}: expected an octreg.SurfaceCloud, got "
                                    f"{type(cloud).__name__}")
    if config is None:
        return RegistrationConfig()
    if not isinstance(config, RegistrationConfig):
        raise ConfigurationError(f"register config: expected an octreg.RegistrationConfig or "
                                 f"None, got {type(config).__name__}")
    return config


def _cpd(aligned: np.ndarray, target: np.ndarray, cfg: CPDConfig):
    """CPD of the aligned cloud downsampled to cfg.spacing onto the target (seed 000)."""
    nodes = voxel_downsample(aligned, cfg.spacing)
    res = cpd_nonrigid(nodes, target, cfg.alpha, cfg.beta, max_iterations=cfg.max_iterations,
                       tolerance=cfg.tolerance, w=cfg.w)
    return res, NonrigidMap(nodes, res.displacement, min(cfg.neighbours, len(nodes)))


def _moved(points: np.ndarray, T: np.ndarray, deform: NonrigidMap | None) -> np.ndarray:
    """Corrected-frame points (N, 3) through the pose T and the nonrigid deformation."""
    p = transform_points(T, points)
    return p if deform is None else deform(p)


def annotations(cloud: SurfaceCloud) -> np.ndarray:
    """(2 + K, 3) [m]: fovea, ONH and the K fiducials (if any) of ``cloud``."""
    extra = cloud.landmarks.as_array()
    return extra if cloud.fiducials is None else np.vstack([extra, cloud.fiducials])


def _deform(cmap: CurvatureMap | EllipsoidMap | None, source: SurfaceCloud):
    """(corrected cloud, corrected [fovea, onh, *fiducials]) under the CC map (or unchanged)."""
    extra = annotations(source)
    if cmap is None:
        return source.points, extra
    moved = cmap(np.vstack([source.points, extra]))
    return moved[:len(source.points)], moved[len(source.points):]
