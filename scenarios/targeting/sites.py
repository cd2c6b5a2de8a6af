"""Where the targeted sites really are (truth: the evaluation's side only).

A site is a retina point given by its tangent coordinates xy about the fovea (``sim.eye``).
At the diagnostic OCT it lies on the diagnosis-time eye; at surgery it is the same material
point (``sim.deformation.material_xy``: it keeps its radial line) on the surgery-time eye. The
intended tip position is the site moved ``standoff`` back along the instrument's axis at it:
from the RCM toward the site (RCM robot), or the probe's upright axis (SHER)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.deformation import material_xy
from sim.frames import apply


@dataclass(frozen=True)
class Sites:
    """names (K,); xy (K, 2) tangent coordinates [m] at the diagnostic OCT; standoff (K,) [m]."""

    names: tuple[str, ...]
    xy: np.ndarray
    standoff: np.ndarray


def sites_of(spec) -> Sites:
    """The sites of a ``specs.TargetingSpec`` as arrays."""
    names, x, y, standoff = zip(*spec.sites)
    return Sites(tuple(names), np.column_stack([x, y]), np.array(standoff))


def at_diagnosis(sites: Sites, oct_eye, T_world_eye: np.ndarray) -> np.ndarray:
    """(K, 3) world points [m] of the sites on the eye the diagnostic OCT imaged."""
    return apply(T_world_eye, oct_eye.surface(sites.xy, wires=False))


def at_surgery(sites: Sites, oct_eye, eye, T_world_eye: np.ndarray) -> np.ndarray:
    """(K, 3) world points [m] of the same material points on the eye at surgery (rest pose)."""
    return apply(T_world_eye, eye.surface(material_xy(oct_eye, eye, sites.xy), wires=False))


def intended(points: np.ndarray, axes: np.ndarray, standoff: np.ndarray) -> np.ndarray:
    """(K, 3) where the tip is meant to stop: each point moved ``standoff`` [m] back along its
    unit axis (K, 3) (the axis points into the eye, toward the retina)."""
    return points - standoff[:, None] * axes


def rcm_axes(points: np.ndarray, rcm: np.ndarray) -> np.ndarray:
    """(K, 3) unit axes from the RCM (3,) toward each point (K, 3): the RCM robot's tool line."""
    d = points - np.asarray(rcm, dtype=float)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def tool_axes(points: np.ndarray, rcm: np.ndarray | None, home_axis) -> np.ndarray:
    """(K, 3) the instrument's unit axes at the points: from the RCM (3,) if there is one,
    else the probe's fixed axis ``home_axis`` (3,) (``home_axis()``: computed only then)."""
    if rcm is not None:
        return rcm_axes(points, rcm)
    axis = np.asarray(home_axis(), dtype=float)
    return np.broadcast_to(axis / np.linalg.norm(axis), points.shape).copy()
