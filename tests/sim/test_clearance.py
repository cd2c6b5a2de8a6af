"""The instrument's clearance from the eye along driven paths: a path into the tissue raises
PenetrationError at its first sample inside (closed form on a featureless sphere), a standoff
below the safety margin is refused, and the issue's 0.6 mm model-eye scan never runs with the
tip inside the retina."""

import dataclasses

import numpy as np
import pytest

from sim.clearance import clearance, end_face
from sim.errors import ConfigurationError, PenetrationError
from sim.eye import model_eye, porcine
from sim.frames import apply
from sim.motion import drive
from sim.scan import scan
from sim.scene import build_scene
from sim.trajectories import SAFETY_MARGIN, pattern, plan

SPHERE = dataclasses.replace(model_eye(), name="sphere", pit_depth=0.0, cup_depth=0.0,
                             rim_height=0.0, vessel_height=0.0, wires=(), fiducials_xy=())


@pytest.fixture(scope="module")
def sphere_scene():
    return build_scene(SPHERE, "sher", "iioct_probe")


@pytest.fixture(scope="module")
def model_scene():
    return build_scene(model_eye(), "sher", "iioct_probe")


def _clearance(scene, motion):
    t = motion.truth
    return clearance(scene.model, scene.rig.site_id, scene.eye, scene.T_world_eye,
                     scene.closed_sky, t.positions, t.directions)


def test_the_probe_ends_in_its_shaft(sphere_scene):
    radius, length = end_face(sphere_scene.model, sphere_scene.rig.site_id)
    assert (radius, length) == pytest.approx((0.25e-3, 35e-3))       # iioct_probe README


def test_a_dive_into_the_retina_raises_at_the_first_sample_inside(sphere_scene):
    """Straight down at 1 mm lateral: the end face's outer rim (radius r) leaves the vitreous
    first, where (x0 + r)^2 + z^2 > R^2 (closed form, sphere about the eye centre)."""
    scene, R = sphere_scene, SPHERE.radius
    centre = scene.T_world_eye[:3, 3]
    x0 = 1e-3
    top = centre + [x0, 0.0, -np.sqrt(R ** 2 - x0 ** 2) + 0.1e-3]
    motion = drive(scene.rig, [top, top - [0.0, 0.0, 0.2e-3]], np.random.default_rng(0),
                   mode="kinematic", speed=1e-3, rate=1000.0)          # 1 µm per sample
    p = motion.truth.positions - centre
    np.testing.assert_allclose(motion.truth.directions, [[0.0, 0.0, -1.0]] * len(p), atol=1e-9)
    r = 0.25e-3
    beyond = np.hypot(np.hypot(p[:, 0], p[:, 1]) + r, p[:, 2]) - R
    first = int(np.flatnonzero(beyond > 0)[0])
    assert 10 < first < len(p) - 10
    with pytest.raises(PenetrationError) as err:
        _clearance(scene, motion).check(motion.times)
    e = err.value
    assert (e.index, e.time, e.geom) == (first, motion.times[first], "sphere/retina")
    assert e.depth == pytest.approx(beyond[first], abs=0.5e-6)
    assert f"sample {first}" in str(e) and "µm" in str(e)


def test_the_planned_path_keeps_the_standoff_from_the_actual_retina():
    """Along the beam, the tip is ``standoff`` from a point of EyeSpec.surface (pit, ONH,
    vessels, wires) and the beam meets no retina before it."""
    eye, standoff = model_eye(), 0.5e-3
    T = np.eye(4)
    T[:3, 3] = [0.01, -0.02, 0.06]
    p = pattern("T2", 300e-6, eye.onh)
    rcm = apply(T, np.array([0.0, -7.9e-3, 6.6e-3]))
    for kw in ({}, {"beam": [0.0, 0.0, -1.0]}, {"rcm_world": rcm}):
        tips, beams = plan(p, eye, T, standoff, safety_margin=0.0, **kw)
        hit = (tips + standoff * beams - T[:3, 3])                     # eye frame (R = I)
        on = eye.surface(eye.tangent_xy(hit))
        np.testing.assert_allclose(hit, on, atol=1e-6)                  # on the actual retina
        s = np.linspace(0.0, 0.98, 50)[None, :, None] * standoff
        before = (tips - T[:3, 3])[:, None] + s * beams[:, None]
        assert eye.radial_gap(before.reshape(-1, 3)).min() > 0      # nothing nearer on the beam
    assert np.ptp(eye.height(p.xy)) > 250e-6                      # the features are in the way


def test_a_standoff_below_the_safety_margin_is_refused(model_scene):
    p = pattern("T2", 300e-6, model_scene.eye.onh)
    with pytest.raises(ConfigurationError, match=r"standoff: expected >= the instrument's "
                                                 r"safety margin 0\.615 mm .* got 0\.100 mm"):
        scan(model_scene, p, np.random.default_rng(0), standoff=0.1e-3)
    with pytest.raises(ConfigurationError, match="expected below the iiOCT range 12.80 mm"):
        scan(model_scene, p, np.random.default_rng(0), standoff=13e-3)
    assert SAFETY_MARGIN == pytest.approx(0.615e-3)


def test_the_issue_model_eye_at_0_6_mm_never_runs_with_the_tip_inside(model_scene):
    """Seed-000 model eye, standoff 0.6 mm: refused by the default margin; with the margin
    lowered the path keeps 0.6 mm from the actual retina along the beam and the probe stays
    out of it; the old path, laid on a 10 mm sphere, raises PenetrationError instead of ok."""
    scene, rng = model_scene, np.random.default_rng(3)
    p = pattern("T2", 300e-6, scene.eye.onh)
    with pytest.raises(ConfigurationError, match="safety margin"):
        scan(scene, p, rng, standoff=0.6e-3)
    s = scan(scene, p, rng, standoff=0.6e-3, safety_margin=0.5e-3)
    assert s.clearance.distance.min() > 0
    assert abs(np.nanmedian(s.mscan.truth.distance) - 0.6e-3) < 10e-6
    old = _on_10_mm_sphere(p, scene) + [0.0, 0.0, 0.6e-3]                 # beam straight down
    motion = drive(scene.rig, old, rng, mode="kinematic",
                   speed=float(np.median(np.linalg.norm(np.diff(old, axis=0), axis=1))) * 50,
                   rate=50.0)
    tip_gap = scene.eye.radial_gap(motion.truth.positions - scene.T_world_eye[:3, 3])
    with pytest.raises(PenetrationError, match="model_eye/retina") as err:
        _clearance(scene, motion).check(motion.times)
    assert (tip_gap < 0).mean() > 0.9 and err.value.index <= np.flatnonzero(tip_gap < 0)[0]
    assert err.value.depth > 0


def test_the_margin_is_what_the_onh_cup_needs(model_scene):
    """Below the margin the probe's end face reaches into the ONH cup's wall: PenetrationError
    (the margin is not a formality)."""
    p = pattern("T2", 300e-6, model_scene.eye.onh)
    with pytest.raises(PenetrationError, match="model_eye/retina") as err:
        scan(model_scene, p, np.random.default_rng(0), standoff=0.36e-3, safety_margin=0.0)
    onh = np.asarray(model_scene.eye.onh)
    record = err.value.index
    assert err.value.time == pytest.approx(record / 50.0)
    assert 0 < err.value.depth < 100e-6
    assert np.linalg.norm(p.xy - onh, axis=1).min() < 1e-3


def test_a_scan_through_a_closed_eye_from_above_hits_the_cornea():
    """SHER's upright probe over a closed-sky eye: its shaft crosses the cornea and the lens."""
    scene = build_scene(porcine(), "sher", "iioct_probe", closed_sky=True)
    with pytest.raises(PenetrationError, match="porcine/cornea_front") as err:
        scan(scene, pattern("T2", 300e-6, scene.eye.onh), np.random.default_rng(0))
    assert err.value.index == 0 and err.value.depth > 10e-3


def test_scans_record_their_clearance(model_scene):
    p = pattern("T2", 300e-6, model_scene.eye.onh)
    s = scan(model_scene, p, np.random.default_rng(1), safety_margin=0.0, standoff=1e-3)
    assert len(s.clearance.distance) == len(s.motion.times)
    sub = s.select(np.arange(len(p.xy)) % 2 == 0)
    assert len(sub.clearance.distance) == len(sub.motion.times) < len(s.motion.times)


def _on_10_mm_sphere(p, scene):
    """What plan did before: the pattern on a 10 mm sphere about the eye centre (world)."""
    z = -np.sqrt(10e-3 ** 2 - np.sum(p.xy ** 2, axis=1))
    return apply(scene.T_world_eye, np.column_stack([p.xy, z]))
