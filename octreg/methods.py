"""Registration methods brought from outside: any function

    method(source: SurfaceCloud, target: SurfaceCloud, params: dict) -> T | mapping

returning a (4, 4) ``T_target_source`` or a callable that maps (N, 3) source points [m] into
the target frame (a nonrigid method). ``register_with`` runs one and judges it as ``register``
judges the built-in pipeline (step 5: MFME of the mapped fiducials, eq. 7; the cropped Chamfer
distance, eq. 8), so every method is compared on the same figures. The method gets the clouds
as the pipeline does (raw OCT cloud, iiOCT cloud, their annotations) and nothing else; what it
returns is checked before it is used: a wrong type or shape, NaN or a mapping that changes the
number of points is a ``MethodError``, as is an exception raised inside the method.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import MethodError
from .metrics import check_crop_radius
from .pipeline import PipelineResult, RegistrationConfig, SurfaceCloud, annotations, judged
from .sphere import fit_sphere
from .validation import transform_points

Method = Callable[[SurfaceCloud, SurfaceCloud, dict], object]
_RIGID_ROW = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Mapping:
    """The checked mapping of a nonrigid method: (N, 3) source points -> (N, 3) target frame."""

    function: Callable
    name: str

    def __call__(self, points: np.ndarray) -> np.ndarray:
        out = _called(self.function, points, name=self.name)
        return checked_points(out, len(points), self.name)


def register_with(method: Method, source: SurfaceCloud, target: SurfaceCloud,
                  params: dict | None = None, name: str = "plugin",
                  chamfer_crop="auto") -> PipelineResult:
    """Register ``source`` onto ``target`` with ``method`` (called once with ``params``, {} by
    default) and judge it; ``name`` labels errors and the result. Raises MethodError."""
    check_crop_radius(chamfer_crop)
    t0 = time.perf_counter()
    out = _called(method, source, target, dict(params or {}), name=name)
    T, mapping = as_outcome(out, name)
    t_method = time.perf_counter() - t0
    extra = annotations(source)
    p = np.vstack([source.points, extra])
    moved = mapping(p) if mapping is not None else transform_points(T, p)
    m = judged(moved, len(source.points), source.fiducials is not None, target, chamfer_crop)
    sphere_src, sphere_tgt = fit_sphere(source.points), fit_sphere(target.points)
    return PipelineResult(
        config=RegistrationConfig(curvature_correction=False, chamfer_crop=chamfer_crop),
        sphere_source=sphere_src, sphere_target=sphere_tgt,
        sphere_corrected=sphere_src if mapping is None else fit_sphere(m.registered),
        curvature_map=None, raw=source.points, corrected=source.points, aligned=m.registered,
        registered=m.registered, T_init=np.eye(4), T_target_source=T, icp=None,
        landmarks_registered=m.landmarks, fiducials_registered=m.fiducials, mfme=m.mfme,
        chamfer=m.chamfer, timings_s={name: t_method,
                                      "metrics": time.perf_counter() - t0 - t_method},
        method=name, mapping=mapping)


def as_outcome(out, name: str) -> tuple[np.ndarray, Mapping | None]:
    """(T_target_source (4, 4), None) for a returned pose, (identity, Mapping) for a returned
    callable; MethodError for anything else."""
    if callable(out):
        return np.eye(4), Mapping(out, name)
    try:
        T = np.asarray(out, dtype=float)
    except (TypeError, ValueError):
        T = None
    if T is None or T.shape != (4, 4):
        got = type(out).__name__ if T is None or T.ndim == 0 else f"an array of shape {T.shape}"
        raise MethodError(f"method {name!r}: expected a (4, 4) T_target_source or a callable "
                          f"mapping (N, 3) source points, got {got}")
    if not np.isfinite(T).all():
        raise MethodError(f"method {name!r}: returned a T_target_source holding NaN or inf:\n{T}")
    if not np.allclose(T[3], _RIGID_ROW, atol=1e-9):
        raise MethodError(f"method {name!r}: expected a homogeneous T_target_source with last "
                          f"row [0, 0, 0, 1], got {T[3].tolist()}")
    return T, None


def checked_points(out, n: int, name: str) -> np.ndarray:
    """A mapping's output as (n, 3) finite float64; MethodError otherwise."""
    try:
        p = np.asarray(out, dtype=float)
    except (TypeError, ValueError):
        raise MethodError(f"method {name!r}: its mapping returned {type(out).__name__}, "
                          f"expected an ({n}, 3) array") from None
    if p.shape != (n, 3):
        raise MethodError(f"method {name!r}: its mapping returned shape {p.shape} for {n} "
                          f"points, expected ({n}, 3)")
    if not np.isfinite(p).all():
        bad = int((~np.isfinite(p).all(axis=1)).sum())
        raise MethodError(f"method {name!r}: its mapping returned {bad} of {n} points with NaN "
                          f"or inf")
    return p


def _called(fn, *args, name: str):
    """fn(*args); an exception inside it becomes a MethodError naming the method."""
    try:
        return fn(*args)
    except MethodError:
        raise
    except Exception as exc:          # a plugin may raise anything: report it, never crash
        raise MethodError(f"method {name!r} raised {type(exc).__name__}: {exc}") from exc
