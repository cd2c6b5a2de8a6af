"""``eyesim demo``: the seed-000 pipeline on closed-form analytic clouds of both eyes, CC off
and on, no MuJoCo: analytic iiOCT and fan-scan OCT clouds (``sim.synthetic``), registered by
``octreg.register``, evaluated against the exact truth.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from octreg import Landmarks, SurfaceCloud, register
from sim.eye import preset
from sim.synthetic import Measured, PairSettings, make_pair

from .evaluation import true_fiducial_tre
from .schema import PipelineSection
from .specs import pipeline_config

# the scenarios' default pipeline (schema defaults), CC off and on
DEMO_PIPELINE = {cc: pipeline_config(PipelineSection(curvature_correction=cc))
                 for cc in (False, True)}


def _cloud(m: Measured) -> SurfaceCloud:
    return SurfaceCloud(m.points, Landmarks.from_array(m.landmarks), m.fiducials)


def run_eye(eye: str, rng: np.random.Generator, settings: PairSettings = PairSettings(),
            progress: Callable[[str], None] = lambda _: None) -> dict:
    """Figures of one eye [mm / µm], without and with CC."""
    pair = make_pair(preset(eye), rng, settings)
    source, target = _cloud(pair.source), _cloud(pair.target)
    out = {"eye": eye, "n_oct_points": len(source.points), "n_iioct_points": len(target.points),
           "radius_true_mm": pair.truth.radius * 1e3}
    for cc in (False, True):
        progress(f"{eye}: registering, CC {'on' if cc else 'off'}")
        res = register(source, target, DEMO_PIPELINE[cc])
        tag = "with_cc" if cc else "without_cc"
        tre = true_fiducial_tre(res, pair.truth.fiducials_oct, pair.truth.fiducials_world)
        out.update({
            "radius_iioct_mm": res.sphere_target.radius * 1e3,
            "radius_oct_before_cc_mm": res.sphere_source.radius * 1e3,
            f"mfme_um_{tag}": res.mfme * 1e6,
            f"cd_um_{tag}": res.chamfer * 1e6,
            f"tre_um_{tag}": float(tre.mean() * 1e6),
            f"icp_fitness_{tag}": res.icp.fitness,
            f"icp_condition_{tag}": res.icp.condition_number,
            f"timings_s_{tag}": res.timings_s,
        })
        if cc:
            out["radius_oct_after_cc_mm"] = res.sphere_corrected.radius * 1e3
    return out


def run_demo(eyes: list[str], seed: int,
             progress: Callable[[str], None] = lambda _: None) -> list[dict]:
    """One row of figures per eye; one Generator seeded once drives every sample."""
    rng = np.random.default_rng(seed)
    return [run_eye(eye, rng, progress=progress) for eye in eyes]
