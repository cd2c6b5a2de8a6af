"""``RegistrationConfig(curvature_model="ellipsoid")`` in the whole pipeline: on an ellipsoidal
eye it registers better than seed 000's sphere CC, on a spherical one its surface fit is as
good (synthetic fan-scan pairs, ``sim.synthetic``)."""

import dataclasses

import numpy as np
import pytest

from octreg import ICPConfig, Landmarks, RegistrationConfig, SurfaceCloud, register
from sim.eye import preset
from sim.synthetic import PairSettings, make_pair

SETTINGS = PairSettings(iioct_spacing=100e-6, oct_grid=(256, 96))
COARSE = ICPConfig(coarse_distance=80e-6, normal_neighbours=10, on_failure="keep")


def _runs(axes, seed):
    """(true TRE [m], CD [m]) per curvature model on one synthetic pair."""
    eye = preset("model_eye")
    if axes is not None:
        eye = dataclasses.replace(eye, semi_axes=tuple(a * eye.radius for a in axes))
    pair = make_pair(eye, np.random.default_rng(seed), SETTINGS)
    src, tgt = (SurfaceCloud(m.points, Landmarks.from_array(m.landmarks), m.fiducials)
                for m in (pair.source, pair.target))
    out = {}
    for model in ("sphere", "ellipsoid"):
        res = register(src, tgt, RegistrationConfig(curvature_model=model, icp=COARSE))
        tre = np.linalg.norm(res.map_points(pair.truth.fiducials_oct)
                             - pair.truth.fiducials_world, axis=1).mean()
        out[model] = (tre, res.chamfer)
    return out


def test_ellipsoid_cc_registers_an_ellipsoidal_eye_better():
    """Semi-axes 7 % and 3 % over the fovea's: over three seeds a lower mean true TRE, and a
    lower CD in every one."""
    runs = [_runs((1.07, 1.03, 1.0), seed) for seed in (1, 2, 3)]
    tre = {m: np.mean([r[m][0] for r in runs]) for m in ("sphere", "ellipsoid")}
    assert tre["ellipsoid"] < tre["sphere"]
    assert all(r["ellipsoid"][1] < r["sphere"][1] for r in runs)


def test_ellipsoid_cc_fits_a_spherical_eye_as_well():
    r = _runs(None, 1)
    assert r["ellipsoid"][1] == pytest.approx(r["sphere"][1], rel=0.05)
