"""The simulated annotator of seed 000: it picks the fovea, the ONH and the fiducials among the
measured points of each cloud, or derives them from points it picked there, aiming at the true
point with the error model the ``AnnotatorSpec`` selects per landmark (``landmarks``): the one
place outside the evaluation where the simulator's truth is read, as a human annotator sees the
real eye. It never returns the truth itself.

"gaussian" (every default, the first release): truth + N(0, sigma) per axis, the nearest cloud
point. The other models click en face in the cloud's local tangent plane (``picking``) and
need the eye's geometry: ``annotate(..., eye=scene.eye, T_world_eye=scene.T_world_eye)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from scipy.spatial import cKDTree

from octreg import Landmarks, SurfaceCloud, to_zup
from sim.eye import EyeSpec
from sim.frames import apply

from ..errors import ConfigurationError
from . import fiducials as wires
from .acquire import IioctCloud, OctCloud
from .landmarks import centre_offsets, pit_offsets, pit_radius, rim_aims
from .picking import LocalFrame, fit_circle, local_frame
from .specs import AnnotatorSpec

GAUSSIAN = "gaussian"
FRAME_MARGIN = 0.5e-3     # [m] cloud kept around a landmark beyond the farthest click
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True, eq=False)
class CloudView:
    """One cloud as the annotator sees it: points (N, 3) [m] and a tree over them; to_cloud
    maps world points (M, 3) [m] to where the cloud shows them (NaN outside its field); up
    (3,) toward the vitreous; depth [m] the depth resolution of the pit model."""

    points: np.ndarray
    tree: cKDTree
    to_cloud: Callable[[np.ndarray], np.ndarray]
    up: np.ndarray
    depth: float


@dataclass(frozen=True, eq=False)
class EyeGeometry:
    """The eye as the annotator sees it: its spec and pose T_world_eye (4, 4)."""

    spec: EyeSpec
    T_world_eye: np.ndarray

    def world(self, xy: np.ndarray) -> np.ndarray:
        """(M, 3) world surface points [m] (wire tops included) at tangent xy (M, 2) [m]."""
        return apply(self.T_world_eye, self.spec.surface(np.atleast_2d(xy)))


def annotate(spec: AnnotatorSpec, truth, oct_cloud: OctCloud, target: IioctCloud,
             reference: IioctCloud, rngs: dict, *, eye: EyeSpec | None = None,
             T_world_eye: np.ndarray | None = None,
             T_measured_world: np.ndarray | None = None, truth_oct=None,
             eye_oct: EyeSpec | None = None) -> tuple[SurfaceCloud, SurfaceCloud]:
    """(source, target) clouds with their annotations. In the OCT cloud: landmarks and
    fiducials; on the iiOCT side the landmarks in the run's cloud (they drive the
    registration) and the fiducials in the evaluation reference (they only evaluate it).
    ``truth``: the scene's ``EyeTruth`` (world frame); ``eye``, ``T_world_eye`` (4, 4): the
    scene's eye and pose, needed by every model but "gaussian"; T_measured_world (4, 4): the
    frame the robot measures the iiOCT cloud in, where the annotator sees the eye's features
    (None: the world); truth_oct, eye_oct: the eye at the diagnostic OCT if it changed before
    surgery (None: ``truth``, ``eye``)."""
    source = annotate_oct(spec, truth if truth_oct is None else truth_oct, oct_cloud,
                          rngs["annotate_oct"], eye=eye if eye_oct is None else eye_oct,
                          T_world_eye=T_world_eye)
    return source, annotate_iioct(spec, truth, target, reference, rngs["annotate_iioct"],
                                  eye=eye, T_world_eye=T_world_eye,
                                  T_measured_world=T_measured_world)


def annotate_oct(spec: AnnotatorSpec, truth, oct_cloud: OctCloud, rng: np.random.Generator,
                 *, eye: EyeSpec | None = None,
                 T_world_eye: np.ndarray | None = None) -> SurfaceCloud:
    """The OCT cloud with its landmarks and fiducials; ``truth``, ``eye``: the eye at the
    diagnostic OCT (``annotate``). Depends on nothing of the iiOCT side: a sweep annotates
    each OCT once."""
    geo = _geometry(spec, eye, T_world_eye)
    image = oct_cloud.cscan.truth.world_to_image
    oct_view = _view(oct_cloud.points, lambda w: to_zup(image(w)), UP, spec.depth_oct)
    in_oct = oct_view.to_cloud(np.vstack([truth.fovea, truth.onh, truth.fiducials]))
    _check_imaged(in_oct, oct_cloud)
    landmarks = _landmarks(spec, oct_view, in_oct[:2], geo, rng)
    fiducials = _fiducials(spec, oct_view, in_oct[2:], geo, rng)
    return SurfaceCloud(oct_cloud.points, Landmarks(*landmarks), fiducials)


def _check_imaged(in_oct: np.ndarray, oct_cloud: OctCloud) -> None:
    """ConfigurationError naming the landmarks and fiducials (rows fovea, ONH, fiducials...)
    the diagnostic OCT does not show (outside its field: no A-scan passes them)."""
    lost = np.flatnonzero(~np.all(np.isfinite(in_oct), axis=1))
    if len(lost):
        names = [("fovea", "ONH")[i] if i < 2 else f"fiducial {i - 2}" for i in lost]
        du, _, dw = oct_cloud.cscan.voxel_size
        U, _, W = oct_cloud.cscan.volume.shape
        raise ConfigurationError(
            f"annotator: expected the fovea, the ONH and every fiducial inside the diagnostic "
            f"OCT's field ({U * du * 1e3:.1f} x {W * dw * 1e3:.1f} mm), got "
            f"{', '.join(names)} outside it; widen oct.field_mm")


def annotate_iioct(spec: AnnotatorSpec, truth, target: IioctCloud, reference: IioctCloud,
                   rng: np.random.Generator, *, eye: EyeSpec | None = None,
                   T_world_eye: np.ndarray | None = None,
                   T_measured_world: np.ndarray | None = None) -> SurfaceCloud:
    """The run's iiOCT cloud with its landmarks, and the fiducials picked in the evaluation
    reference (``annotate``)."""
    geo = _geometry(spec, eye, T_world_eye)
    up = UP if geo is None else geo.T_world_eye[:3, 2]
    measured, up = _measured(T_measured_world, up)
    target_view = _view(target.points, measured, up, spec.depth_iioct)
    reference_view = target_view if reference is target else \
        _view(reference.points, measured, up, spec.depth_iioct)
    world = np.vstack([truth.fovea, truth.onh, truth.fiducials])
    landmarks = _landmarks(spec, target_view, measured(world[:2]), geo, rng)
    fiducials = _fiducials(spec, reference_view, measured(world[2:]), geo, rng)
    return SurfaceCloud(target.points, Landmarks(*landmarks), fiducials)


def pick(cloud: np.ndarray, true_points: np.ndarray, sigma: float,
         rng: np.random.Generator) -> np.ndarray:
    """The cloud (N, 3) points nearest to true points (K, 3) [m] displaced by N(0, sigma)."""
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return cloud[cKDTree(cloud).query(aimed)[1]]


def _gaussian(view: CloudView, true_points: np.ndarray, sigma: float,
              rng: np.random.Generator) -> np.ndarray:
    """``pick`` with the view's tree: (K, 3) cloud points."""
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return view.points[view.tree.query(aimed)[1]]


def _landmarks(spec, view, true, geo, rng) -> tuple[np.ndarray, np.ndarray]:
    """(fovea, onh) picked in the view, true (2, 3) [m] in its frame; fovea draws first."""
    fovea = _fovea(spec, view, true[0], geo, rng)
    return fovea, _onh(spec, view, true[1], geo, rng)


def _fovea(spec, view, p, geo, rng) -> np.ndarray:
    if spec.fovea == GAUSSIAN:
        return _gaussian(view, p[None], spec.sigma, rng)[0]
    e = geo.spec
    if e.fovea_is_wire:
        return _lone_wire_click(spec, view, p, (0.0, 0.0), geo, rng)
    reach = pit_radius(e.pit_depth, e.pit_sigma, view.depth) + FRAME_MARGIN
    offset = pit_offsets(e.pit_depth, e.pit_sigma, view.depth, rng)
    return _frame(view, p, reach).snap(offset)[0]


def _onh(spec, view, p, geo, rng) -> np.ndarray:
    if spec.onh == GAUSSIAN:
        return _gaussian(view, p[None], spec.sigma, rng)[0]
    r = geo.spec.rim_radius
    if spec.onh == "centre":
        offset = centre_offsets(2.0 * r, spec.onh_centre_fraction, rng)
        return _frame(view, p, r + FRAME_MARGIN).snap(offset)[0]
    return _boundary(spec, view, p, geo, rng)


def _boundary(spec, view, p, geo, rng) -> np.ndarray:
    """The centre of the circle fitted to points clicked on the disc margin, at the height of
    the cloud there (seed 000's proposal: "annotating the optic disc boundary")."""
    e = geo.spec
    angles, errors = rim_aims(e.rim_radius, spec.onh_rim_fraction, spec.onh_rim_points, rng)
    xy = np.asarray(e.onh) + e.rim_radius * np.column_stack([np.cos(angles), np.sin(angles)])
    frame = _frame(view, p, 2.0 * e.rim_radius + FRAME_MARGIN)
    rim = frame.to_local(view.to_cloud(geo.world(xy)))[:, :2]
    ok = np.isfinite(rim).all(axis=1)
    radial = rim[ok] / np.linalg.norm(rim[ok], axis=1, keepdims=True)
    clicked = frame.to_local(frame.snap(rim[ok] + errors[ok, None] * radial))
    return frame.on_surface(fit_circle(clicked[:, :2])[0])


def _fiducials(spec, view, true, geo, rng) -> np.ndarray:
    """(K, 3) fiducials picked (or derived) in the view, true (K, 3) [m] in its frame."""
    if spec.fiducials == GAUSSIAN:
        return _gaussian(view, true, spec.sigma, rng)
    out = [_fiducial(spec, view, p, xy, geo, rng)
           for p, xy in zip(true, geo.spec.fiducials_xy)]
    return np.array(out, dtype=float).reshape(-1, 3)


def _fiducial(spec, view, p, xy, geo, rng) -> np.ndarray:
    through = wires.wires_through(geo.spec, xy)
    if len(through) == 1:
        return _lone_wire_click(spec, view, p, xy, geo, rng, fitted=spec.fiducials == "fitted")
    if len(through) != 2:
        raise ConfigurationError(f"fiducials = {spec.fiducials!r}: expected a fiducial on one "
                                 f"wire or at the crossing of two, got {len(through)} wires "
                                 f"through {np.round(np.asarray(xy) * 1e3, 3)} mm")
    frame, tops = _frame(view, p, spec.wire_span + FRAME_MARGIN), _tops(view, geo)
    dirs = np.array([wires.direction(frame, tops, np.asarray(xy), w) for w in through])
    if spec.fiducials == "click":
        radii = np.array([0.5 * w.diameter for w in through])
        return wires.click_crossing(frame, dirs, radii, rng)
    return wires.fit_crossing(frame, tops, np.asarray(xy), through, dirs, spec.wire_span,
                              spec.wire_points, rng)


def _lone_wire_click(spec, view, p, xy, geo, rng, fitted: bool = False) -> np.ndarray:
    """A lone wire's top at its middle ``xy`` (2,) [m]: clicked, or projected onto the
    wire's fitted line."""
    through = wires.wires_through(geo.spec, xy)
    if len(through) != 1:
        raise ConfigurationError(f"annotator: expected one wire through the fovea of an eye "
                                 f"whose fovea is a wire, got {len(through)}")
    frame, tops = _frame(view, p, spec.wire_span + FRAME_MARGIN), _tops(view, geo)
    d = wires.direction(frame, tops, np.asarray(xy, dtype=float), through[0])
    if fitted:
        return wires.fit_lone(frame, tops, np.asarray(xy), through[0], d, spec.wire_span,
                              spec.wire_points, spec.wire_midpoint_fraction, rng)
    return wires.click_lone(frame, d, through[0], spec.wire_midpoint_fraction, rng)


def _frame(view: CloudView, p: np.ndarray, reach: float) -> LocalFrame:
    return local_frame(view.points, view.tree, p, view.up, reach)


def _tops(view: CloudView, geo: EyeGeometry):
    return lambda xy: view.to_cloud(geo.world(xy))


def _measured(T: np.ndarray | None, up: np.ndarray):
    """(world -> measured-frame map of (N, 3) points, up in that frame)."""
    if T is None:
        return np.asarray, up
    T = np.asarray(T, dtype=float)
    return (lambda w: apply(T, w)), T[:3, :3] @ np.asarray(up, dtype=float)


def _view(points, to_cloud, up, depth) -> CloudView:
    return CloudView(points, cKDTree(points), to_cloud, np.asarray(up, dtype=float), depth)


def _geometry(spec: AnnotatorSpec, eye, T_world_eye) -> EyeGeometry | None:
    """The eye's geometry, required by every model but "gaussian"."""
    models = {"fovea": spec.fovea, "onh": spec.onh, "fiducials": spec.fiducials}
    other = {k: v for k, v in models.items() if v != GAUSSIAN}
    if not other:
        return None
    if eye is None or T_world_eye is None:
        raise ConfigurationError(f"annotator {other}: expected annotate(..., eye=EyeSpec, "
                                 f"T_world_eye=(4, 4)), got eye={eye!r:.40}, "
                                 f"T_world_eye={T_world_eye!r:.40}")
    return EyeGeometry(eye, np.asarray(T_world_eye, dtype=float))
