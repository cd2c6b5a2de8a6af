"""How well each site was reached (truth: the evaluation's side only).

Per site: the tip where the robot stopped against the intended tip position (``sites``): the
3-D error, its part along the instrument's axis (axial, + = deeper, toward the retina) and
across it (lateral); the retina margin left at the stop and the least margin on the way
(``sim.clearance``: the end face's normal clearance, the wires included); whether any part of
the eye was touched on the way (a clearance below zero: retina, wires, optics, sclera) and
which. The registration's share is measured apart: the mapped site against the site's true
place in the robot's measured frame."""

from __future__ import annotations

import numpy as np

from sim.clearance import clearance_parts

from ..registration.evaluation import in_frame

UM = 1e-6


def site_row(scene, reach, target: np.ndarray, axis: np.ndarray) -> dict:
    """The figures of one reach (``reach.Reach``) against the intended target (3,) [m] on
    the unit approach axis (3,), both world at the eye's rest pose."""
    e = reach.positions[-1] - target
    axial = float(e @ axis)
    parts = clearance_parts(scene.model, scene.rig.site_id, scene.eye, scene.T_world_eye,
                            scene.closed_sky, reach.positions, reach.directions,
                            scene.port_world)
    retina = np.minimum(parts["retina"].distance, parts["wires"].distance)
    low = {name: float(p.distance.min()) for name, p in parts.items()}
    touched = sorted(name for name, d in low.items() if d < 0)
    return {"error_um": float(np.linalg.norm(e)) / UM, "axial_um": axial / UM,
            "lateral_um": float(np.linalg.norm(e - axial * axis)) / UM,
            "margin_um": float(retina[-1]) / UM, "min_margin_um": float(retina.min()) / UM,
            "touched": bool(touched), "touched_parts": touched,
            "reach_time_s": reach.duration}


def mapping_errors(mapped: np.ndarray, sites_world: np.ndarray, frame) -> np.ndarray:
    """(K,) [m] each mapped site (robot's measured frame) from the true site carried into that
    frame (``frame``: T_measured_world, None for an exact robot)."""
    return np.linalg.norm(mapped - in_frame(frame, sites_world), axis=1)


def summary(rows: list[dict]) -> dict:
    """The run's figures over its sites (result.json): targeting_error_um the mean 3-D error,
    with its max, mean |axial| and lateral parts; min_margin_um the least retina margin on any
    approach; how many sites were touched."""
    err = np.array([r["error_um"] for r in rows])
    return {"targeting_error_um": float(err.mean()), "targeting_error_max_um": float(err.max()),
            "targeting_axial_um": float(np.mean([abs(r["axial_um"]) for r in rows])),
            "targeting_lateral_um": float(np.mean([r["lateral_um"] for r in rows])),
            "site_mapping_error_um": float(np.mean([r["mapping_error_um"] for r in rows])),
            "min_margin_um": float(min(r["min_margin_um"] for r in rows)),
            "n_touched": int(sum(r["touched"] for r in rows)), "n_sites": len(rows)}
