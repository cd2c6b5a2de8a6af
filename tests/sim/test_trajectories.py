import dataclasses

import numpy as np
import pytest

from sim.errors import ConfigurationError, UnknownNameError
from sim.eye import model_eye
from sim.trajectories import SPACINGS, pattern, plan, spacing_value, subsample

ONH = (4.0e-3, 0.3e-3)
RATE = 40.0                                     # seed 000's timing example


@pytest.mark.parametrize("name, s, seconds", [("T1", "S1", 1010), ("T2", "S1", 344),
                                               ("T1", "S3", 29), ("T2", "S3", 16)])
def test_acquisition_times_match_seed_000(name, s, seconds):
    v = spacing_value(s)
    p = pattern(name, v, ONH)
    assert p.acquisition_time(v * RATE) == pytest.approx(seconds, rel=0.015, abs=1.0)
    assert subsample(pattern(name, 50e-6, ONH), v).acquisition_time(v * RATE) == \
        pytest.approx(seconds, rel=0.015, abs=1.0)


@pytest.mark.parametrize("spacing", SPACINGS.values())
def test_samples_are_spaced_along_the_path(spacing):
    p = pattern("T2", spacing, ONH)
    for lid in np.unique(p.line):
        step = np.linalg.norm(np.diff(p.xy[p.line == lid], axis=0), axis=1)
        # about S: grid lines fit the field, and chords of the tight first spiral turn are short
        assert step.max() < 1.06 * spacing and np.percentile(np.abs(step / spacing - 1), 95) < 0.06


def test_t1_covers_the_field_and_the_onh():
    p = pattern("T1", 150e-6, ONH)
    assert np.allclose(p.xy.min(axis=0), -5e-3) and np.allclose(p.xy.max(axis=0), 5e-3)
    assert np.min(np.linalg.norm(p.xy - ONH, axis=1)) < 150e-6


def test_t2_parts():
    p = pattern("T2", 50e-6, ONH)
    spiral = p.row < 0
    r = np.linalg.norm(p.xy[spiral], axis=1)
    assert r[0] == 0.0 and r.max() == pytest.approx(5e-3, rel=1e-3)
    angle = np.unwrap(np.arctan2(p.xy[spiral, 1], p.xy[spiral, 0])[1:])
    assert angle[-1] / (2 * np.pi) == pytest.approx(5.0, abs=0.01)         # from theta = 0
    patch = (~spiral) & (np.linalg.norm(p.xy - ONH, axis=1) < 1.5e-3)
    np.testing.assert_allclose(p.xy[patch].mean(axis=0), ONH, atol=1e-6)


def test_subsample_keeps_every_kth_row_and_sample():
    dense = pattern("T1", 50e-6, ONH)
    sub = subsample(dense, 300e-6)
    assert len(sub.xy) == 34 * 34                               # rows/samples 0, 6, ..., 198
    np.testing.assert_allclose(np.unique(np.round(sub.xy[:, 1], 12)),
                               -5e-3 + 300e-6 * np.arange(34), atol=1e-12)
    dense_set = set(map(tuple, np.round(dense.xy, 12)))
    assert all(tuple(p) in dense_set for p in np.round(sub.xy, 12))
    with pytest.raises(ConfigurationError, match="multiple of the dense 5e-05 m, got 7e-05"):
        subsample(dense, 70e-6)


def test_unknown_names():
    with pytest.raises(UnknownNameError, match="T1"):
        pattern("T9", 50e-6, ONH)
    with pytest.raises(UnknownNameError, match="S1"):
        spacing_value("S4")


def test_plan_open_sky_and_under_an_rcm():
    eye = dataclasses.replace(model_eye(), pit_depth=0.0, cup_depth=0.0, rim_height=0.0,
                              vessel_height=0.0, wires=())               # a bare sphere
    p = pattern("T2", 300e-6, ONH)
    T = np.eye(4)
    T[:3, 3] = [0.1, 0.2, 0.05]
    tips, beams = plan(p, eye, T, standoff=3e-3)
    targets = tips + 3e-3 * beams
    np.testing.assert_allclose(np.linalg.norm(targets - T[:3, 3], axis=1), eye.radius,
                               rtol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(beams, axis=1), 1.0)
    rcm = T[:3, 3] + [0.0, -9e-3, 6e-3]
    tips, beams = plan(p, eye, T, standoff=3e-3, rcm_world=rcm)
    through = np.cross(tips - rcm, beams)                  # the beam line passes the RCM
    assert np.abs(through).max() < 1e-15


def test_plan_follows_an_ellipsoidal_eye():
    eye = dataclasses.replace(model_eye(), semi_axes=(11e-3, 10.5e-3, 9.356e-3))
    p = pattern("T1", 300e-6, ONH)
    tips, beams = plan(p, eye, np.eye(4), standoff=1e-3, beam=[0.0, 0.0, -1.0])
    hit = tips + 1e-3 * beams
    np.testing.assert_allclose(hit[:, :2], p.xy, atol=1e-12)         # straight down
    np.testing.assert_allclose(eye.radial_gap(hit), 0.0, atol=1e-8)
