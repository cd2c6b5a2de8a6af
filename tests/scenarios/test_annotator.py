"""The simulated annotator: each error model's spread over many draws against its closed form,
the default fields reproduce the first release's picks bit for bit, the boundary-fitted ONH
and the fitted wire crossings beat their clicked counterparts, every pick is (or derives from)
cloud points, and bad settings fail with expected vs got."""

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from octreg import Landmarks, SurfaceCloud, to_zup
from octreg.segmentation import R_ZUP_OCT
from scenarios.errors import ConfigurationError
from scenarios.registration import landmarks as lm
from scenarios.registration.acquire import STREAMS, Acquirer
from scenarios.registration.annotator import annotate
from scenarios.registration.picking import fit_circle, fit_line, intersect, local_frame
from scenarios.registration.specs import AnnotatorSpec, resolve
from scenarios.schema import load
from scenarios.seeds import streams
from scenarios.shipped import REGISTRATION_FILES
from sim.eye import model_eye, porcine
from sim.eye_model import eye_truth
from sim.frames import apply

DRAWS = 2000
TOL = 0.05                 # relative: 2000 draws put a sample std within ~1.6 % (1 sigma)
T_WORLD_EYE = np.array([[1.0, 0, 0, 0.01], [0, 1.0, 0, -0.02], [0, 0, 1.0, 0.06], [0, 0, 0, 1]])
OCT_PITCH = (24.4e-6, 97.6e-6)      # seed 000, model eye: fast x slow
REALISTIC = dict(fovea="pit", onh="centre", fiducials="click")


def _std_close(samples, expected, tol=TOL):
    return abs(np.std(samples) / expected - 1.0) < tol


def legacy_annotate(spec, truth, oct_cloud, target, reference, rngs):
    """The first release's annotator, verbatim, as the reference of the default fields."""
    world = np.vstack([truth.fovea, truth.onh, truth.fiducials])
    in_oct = to_zup(oct_cloud.cscan.truth.world_to_image(world))
    picks_oct = _legacy_pick(oct_cloud.points, in_oct, spec.sigma, rngs["annotate_oct"])
    landmarks = _legacy_pick(target.points, world[:2], spec.sigma, rngs["annotate_iioct"])
    fiducials = _legacy_pick(reference.points, world[2:], spec.sigma, rngs["annotate_iioct"])
    return (SurfaceCloud(oct_cloud.points, Landmarks(*picks_oct[:2]), picks_oct[2:]),
            SurfaceCloud(target.points, Landmarks(*landmarks), fiducials))


def _legacy_pick(cloud, true_points, sigma, rng):
    aimed = true_points + rng.normal(scale=sigma, size=true_points.shape)
    return cloud[cKDTree(cloud).query(aimed)[1]]


def grid_cloud(eye, lo, hi, pitch, rng, angle=None):
    """A perfect cloud of the eye (world frame): its surface, wires included, sampled on a
    grid of ``pitch`` (2,) [m] over [lo, hi] (2,) [m], random phase and rotation."""
    angle = rng.uniform(0, 2 * np.pi) if angle is None else angle
    c, s = np.cos(angle), np.sin(angle)
    centre, half = (np.add(lo, hi)) / 2, (np.subtract(hi, lo)) / 2 * 1.5
    g = [np.arange(-h, h, p) + rng.uniform(0, p) for h, p in zip(half, pitch)]
    xy = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 2) @ [[c, s], [-s, c]]
    xy = xy + centre
    xy = xy[np.all((xy >= lo) & (xy <= hi), axis=1)]
    return apply(T_WORLD_EYE, eye.surface(xy))


def clouds(points):
    """(OCT cloud, iiOCT cloud) over the same world points, as ``annotate`` reads them: an OCT
    whose image frame is the world (z-up), and an iiOCT cloud."""
    image = SimpleNamespace(world_to_image=lambda w: np.asarray(w) @ R_ZUP_OCT)
    return (SimpleNamespace(points=points, cscan=SimpleNamespace(truth=image)),
            SimpleNamespace(points=points))


def run(spec, eye, points, seed, reference=None):
    truth = eye_truth(eye)
    truth = replace(truth, fovea=apply(T_WORLD_EYE, truth.fovea),
                    onh=apply(T_WORLD_EYE, truth.onh),
                    fiducials=apply(T_WORLD_EYE, truth.fiducials))
    oct_cloud, target = clouds(points)
    reference = target if reference is None else SimpleNamespace(points=reference)
    out = annotate(spec, truth, oct_cloud, target, reference, streams(seed, STREAMS),
                   eye=eye, T_world_eye=T_WORLD_EYE)
    return out, truth


# -- the models' spreads ------------------------------------------------------------------

def test_pit_radius_is_where_the_floor_rises_by_delta():
    d, s, delta = 150e-6, 0.45e-3, 2.8e-6
    r = lm.pit_radius(d, s, delta)
    assert d * (1 - np.exp(-r ** 2 / (2 * s ** 2))) == pytest.approx(delta, rel=1e-12)
    assert r == pytest.approx(s * np.sqrt(2 * delta / d), rel=0.01)    # delta << d


def test_pit_clicks_are_uniform_on_the_disc():
    rng = np.random.default_rng(1)
    r = lm.pit_radius(150e-6, 0.45e-3, 12.5e-6)
    off = lm.pit_offsets(150e-6, 0.45e-3, 12.5e-6, rng, DRAWS)
    assert np.linalg.norm(off, axis=1).max() <= r
    assert _std_close(off[:, 0], r / 2) and _std_close(off[:, 1], r / 2)


def test_centre_clicks_scale_with_the_disc_diameter():
    off = lm.centre_offsets(1.6e-3, 0.05, np.random.default_rng(2), DRAWS)
    assert _std_close(off[:, 0], 80e-6) and _std_close(off[:, 1], 80e-6)


def test_circle_fit_centre_spread():
    rng, radius, n = np.random.default_rng(3), 0.8e-3, 8
    centres = []
    for _ in range(DRAWS):
        angles, errors = lm.rim_aims(radius, 0.052, n, rng)
        centres.append(fit_circle(((radius + errors) * [np.cos(angles), np.sin(angles)]).T)[0])
    expected = lm.circle_centre_std(0.052 * radius, n)
    assert _std_close(np.array(centres)[:, 0], expected)
    assert _std_close(np.array(centres)[:, 1], expected)


def _normals(angle_deg):
    a = np.deg2rad(angle_deg)
    return np.array([[0.0, 1.0], [-np.sin(a), np.cos(a)]])   # wire A along x, B at angle


@pytest.mark.parametrize("angle", [60.0, 90.0, 30.0])
def test_crossing_clicks_fill_the_overlap_of_the_tops(angle):
    normals, radii = _normals(angle), np.array([25e-6, 25e-6])
    off = lm.crossing_offsets(normals, radii, np.random.default_rng(4), DRAWS)
    assert (np.abs(off @ normals.T) <= radii + 1e-18).all()
    cov = lm.crossing_covariance(normals, radii ** 2 / 3)
    for u in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), normals[1]):
        assert _std_close(off @ u, np.sqrt(u @ cov @ u))


def test_lone_wire_clicks():
    off = lm.wire_offsets(50e-6, 40e-6, np.random.default_rng(5), DRAWS)
    assert _std_close(off[:, 0], 40e-6) and _std_close(off[:, 1], 50e-6 / np.sqrt(3))


def test_fitted_crossing_spread():
    rng, normals, a, n = np.random.default_rng(6), _normals(60.0), 25e-6, 16
    dirs = np.array([[-v[1], v[0]] for v in normals])
    s = np.concatenate([-np.linspace(0.2e-3, 0.8e-3, n // 2), np.linspace(0.2e-3, 0.8e-3, n // 2)])
    crossings = []
    for _ in range(DRAWS):
        lines = [fit_line(s[:, None] * d + lm.across_uniform(a, rng, n)[:, None] * nv)
                 for d, nv in zip(dirs, normals)]
        crossings.append(intersect(*lines[0], *lines[1]))
    cov = lm.crossing_covariance(normals, np.full(2, a ** 2 / 3 / n))
    for k in range(2):
        assert _std_close(np.array(crossings)[:, k], np.sqrt(cov[k, k]))


def test_snapping_adds_the_partial_volume_cell():
    """A footprint of one pitch shows the wire's top when it overlaps the wire: the sample
    picked at a click uniform on the top is off the axis by U(-a, a) + U(-pitch/2, pitch/2)."""
    rng, a, pitch = np.random.default_rng(7), 25e-6, np.array([24.4e-6, 31.3e-6])
    across = []
    for _ in range(DRAWS):
        g = [np.arange(-8, 9) * p + rng.uniform(0, p) for p in pitch]
        xy = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 2)
        z = np.where(np.abs(xy[:, 1]) < a + pitch[1] / 2, 0.0, -2 * a)   # wire along x
        pts = np.column_stack([xy, z])
        frame = local_frame(pts, cKDTree(pts), np.zeros(3), np.array([0, 0, 1.0]), 1e-3)
        aim = np.array([[0.0, lm.across_uniform(a, rng, 1)[0]]])
        across.append((frame.to_local(frame.snap(aim, np.array([-a]), 4 * a)) @ frame.basis)
                      [0, 1])
    assert _std_close(across, np.sqrt(a ** 2 / 3 + pitch[1] ** 2 / 12))


# -- the annotator ----------------------------------------------------------------------

def test_default_fields_reproduce_the_first_release_on_synthetic_clouds():
    rng = np.random.default_rng(8)
    for eye in (model_eye(), porcine()):
        pts = grid_cloud(eye, (-3e-3, -3e-3), (5.5e-3, 3e-3), OCT_PITCH, rng)
        ref = grid_cloud(eye, (-3e-3, -3e-3), (5.5e-3, 3e-3), (50e-6, 50e-6), rng)
        spec = AnnotatorSpec(10e-6)
        (src, tgt), truth = run(spec, eye, pts, seed=3, reference=ref)
        oct_cloud, target = clouds(pts)
        old_src, old_tgt = legacy_annotate(spec, truth, oct_cloud, target,
                                           SimpleNamespace(points=ref), streams(3, STREAMS))
        for new, old in ((src, old_src), (tgt, old_tgt)):
            assert np.array_equal(new.landmarks.as_array(), old.landmarks.as_array())
            assert np.array_equal(new.fiducials, old.fiducials)


def test_boundary_fitted_onh_beats_the_clicked_centre():
    eye, rng = model_eye(), np.random.default_rng(9)
    err = {"centre": [], "boundary": []}
    for cloud_seed in range(4):
        pts = grid_cloud(eye, (2.5e-3, -1.2e-3), (5.5e-3, 1.8e-3), OCT_PITCH, rng)
        for model in err:
            for seed in range(25):
                (src, _), truth = run(AnnotatorSpec(10e-6, onh=model), eye, pts, seed)
                err[model].append(np.linalg.norm(src.landmarks.onh - truth.onh))
    assert np.mean(err["boundary"]) < 0.6 * np.mean(err["centre"])


def test_fitted_crossings_beat_the_clicked_ones():
    eye, rng = model_eye(), np.random.default_rng(10)
    err = {"click": [], "fitted": []}
    for cloud_seed in range(4):
        pts = grid_cloud(eye, (-2.8e-3, -2.2e-3), (2.8e-3, 2.8e-3), OCT_PITCH, rng)
        for model in err:
            for seed in range(10):
                (src, _), truth = run(AnnotatorSpec(10e-6, fiducials=model), eye, pts, seed)
                err[model] += list(np.linalg.norm(src.fiducials - truth.fiducials, axis=1))
    assert np.mean(err["fitted"]) < 0.6 * np.mean(err["click"])


def _is_row(points, picks):
    return np.allclose(cKDTree(points).query(np.atleast_2d(picks))[0], 0.0, atol=0.0)


@pytest.mark.parametrize("eye", [model_eye(), porcine()], ids=lambda e: e.name)
def test_picks_are_cloud_points_or_derive_from_them(eye):
    rng = np.random.default_rng(11)
    pts = grid_cloud(eye, (-3.5e-3, -3.5e-3), (5.8e-3, 3.5e-3), OCT_PITCH, rng)
    (src, tgt), truth = run(AnnotatorSpec(10e-6, **REALISTIC), eye, pts, seed=1)
    for cloud in (src, tgt):
        assert _is_row(pts, cloud.landmarks.as_array()) and _is_row(pts, cloud.fiducials)
    fitted = AnnotatorSpec(10e-6, fovea="pit", onh="boundary", fiducials="fitted")
    (src, _), truth = run(fitted, eye, pts, seed=1)
    derived = np.vstack([src.landmarks.onh, src.fiducials])
    assert not np.isin(derived, np.vstack([truth.onh, truth.fiducials])).any()
    assert (cKDTree(pts).query(derived)[0] < 0.6 * OCT_PITCH[1]).all()


def test_porcine_fovea_is_the_central_wire_top():
    eye = porcine()
    pts = grid_cloud(eye, (-2e-3, -2e-3), (5.8e-3, 2e-3), OCT_PITCH, np.random.default_rng(12))
    (src, _), truth = run(AnnotatorSpec(10e-6, fovea="pit"), eye, pts, seed=2)
    local = src.landmarks.fovea - truth.fovea
    assert abs(local[1]) < 0.5 * OCT_PITCH[1] + 50e-6 and abs(local[2]) < 60e-6
    assert abs(local[0]) < 5 * 0.02 * 2e-3


def test_same_seed_same_picks():
    eye = model_eye()
    pts = grid_cloud(eye, (-3e-3, -3e-3), (5.5e-3, 3e-3), OCT_PITCH, np.random.default_rng(13))
    spec = AnnotatorSpec(10e-6, fovea="pit", onh="boundary", fiducials="fitted")
    a, _ = run(spec, eye, pts, seed=4)
    b, _ = run(spec, eye, pts, seed=4)
    assert np.array_equal(a[0].fiducials, b[0].fiducials)
    assert np.array_equal(a[1].landmarks.as_array(), b[1].landmarks.as_array())


# -- bad settings -----------------------------------------------------------------------

@pytest.mark.parametrize("field,value,expected", [
    ("fovea", "pitt", "one of ['gaussian', 'pit']"), ("onh", "rim", "one of"),
    ("fiducials", "fit", "one of"), ("sigma", -1e-6, ">= 0 m"), ("depth_oct", 0.0, "> 0 m"),
    ("depth_iioct", float("nan"), "> 0 m"), ("onh_centre_fraction", -0.1, ">= 0"),
    ("onh_rim_points", 2, "an integer >= 3"), ("wire_points", 8.0, "an integer >= 4"),
    ("wire_span", float("inf"), "> 0 m"), ("wire_midpoint_fraction", "2%", ">= 0")])
def test_bad_settings_say_expected_and_got(field, value, expected):
    with pytest.raises(ConfigurationError, match=f"AnnotatorSpec.{field}: expected") as err:
        AnnotatorSpec(**{"sigma": 10e-6, field: value})
    assert expected in str(err.value) and f"got {value!r}" in str(err.value)


def test_a_model_without_the_eye_says_what_to_pass():
    eye = model_eye()
    truth = eye_truth(eye)
    oct_cloud, target = clouds(eye.surface(np.zeros((1, 2))))
    with pytest.raises(ConfigurationError, match="eye=EyeSpec, T_world_eye"):
        annotate(AnnotatorSpec(1e-5, onh="centre"), truth, oct_cloud, target, target,
                 streams(0, STREAMS))


def test_a_pit_shallower_than_the_depth_resolution_is_refused():
    eye = replace(model_eye(), pit_depth=2e-6)
    pts = grid_cloud(eye, (-1e-3, -1e-3), (5e-3, 1e-3), OCT_PITCH, np.random.default_rng(14))
    with pytest.raises(ConfigurationError, match="deeper than the depth resolution"):
        run(AnnotatorSpec(1e-5, fovea="pit"), eye, pts, seed=0)


# -- a real acquisition -----------------------------------------------------------------

def _acquire(reference: str):
    """(specs, scene, OCT cloud, iiOCT cloud, reference cloud) of the model eye: seed 000's
    512 x 128 OCT grid, a T1 S3 scan acquired, the evaluation reference asked for."""
    scn = load(REGISTRATION_FILES / "model_eye_T1_S3.toml")
    # an exact robot: the iiOCT clouds lie in the world frame the truth is given in
    scn = scn.model_copy(update={
        "trajectory": scn.trajectory.model_copy(update={"source": "acquired"}),
        "evaluation": scn.evaluation.model_copy(update={"reference": reference}),
        "robot": scn.robot.model_copy(update={"error": False})})
    specs = resolve(scn)
    acq = Acquirer()
    target = acq.iioct(specs)[0]
    ref = acq.dense_grid(specs) if reference == "dense_grid" else target
    return specs, acq.scene(specs), acq.oct(specs), target, ref


@pytest.fixture(scope="module")
def acquired():
    return _acquire("trajectory")


def test_default_fields_reproduce_the_first_release_on_an_acquisition(acquired):
    specs, scene, oct_cloud, target, ref = acquired
    first = AnnotatorSpec(specs.annotator.sigma)               # every model at its default
    new = annotate(first, scene.truth, oct_cloud, target, ref, streams(specs.seed, STREAMS))
    old = legacy_annotate(first, scene.truth, oct_cloud, target, ref,
                          streams(specs.seed, STREAMS))
    for a, b in zip(new, old):
        assert np.array_equal(a.landmarks.as_array(), b.landmarks.as_array())
        assert np.array_equal(a.fiducials, b.fiducials)


def _check_on(acquisition, models, max_error):
    """Every pick within max_error [m] of the truth and of the cloud; clicks are cloud points.
    Returns the fiducial errors (2K,) [m], OCT then iiOCT."""
    specs, scene, oct_cloud, target, ref = acquisition
    spec = replace(specs.annotator, **models)
    src, tgt = annotate(spec, scene.truth, oct_cloud, target, ref, streams(specs.seed, STREAMS),
                        eye=scene.eye, T_world_eye=scene.T_world_eye)
    world = np.vstack([scene.truth.fovea, scene.truth.onh, scene.truth.fiducials])
    in_oct = to_zup(oct_cloud.cscan.truth.world_to_image(world))
    errors = []
    for cloud, true, points, fid_points in ((src, in_oct, oct_cloud.points, oct_cloud.points),
                                            (tgt, world, target.points, ref.points)):
        lms, fids = cloud.landmarks.as_array(), cloud.fiducials
        error = np.linalg.norm(np.vstack([lms, fids]) - true, axis=1)
        assert (error < max_error).all()
        errors.append(error[2:])
        for picks, pts in ((lms, points), (fids, fid_points)):
            assert (cKDTree(pts).query(picks)[0] < max_error).all()
            if models is REALISTIC:
                assert _is_row(pts, picks)
    return np.concatenate(errors)


def test_realistic_models_on_an_acquisition(acquired):
    _check_on(acquired, REALISTIC, 400e-6)


@pytest.mark.slow
def test_fitted_models_on_an_acquisition():
    errors = _check_on(_acquire("dense_grid"),
                       dict(fovea="pit", onh="boundary", fiducials="fitted"), 400e-6)
    assert (errors < 40e-6).all()          # a few µm to tens: the lines average the clicks


def test_a_landmark_outside_the_oct_field_is_a_clear_error():
    from scenarios.registration.annotator import _check_imaged

    cloud = SimpleNamespace(cscan=SimpleNamespace(voxel_size=np.array([12e-6, 3e-6, 47e-6]),
                                                  volume=np.zeros((500, 2, 128))))
    shown = np.zeros((5, 3))
    _check_imaged(shown, cloud)                                   # all inside: no error
    shown[[1, 3]] = np.nan
    with pytest.raises(ConfigurationError, match=r"6\.0 x 6\.0 mm\), got ONH, fiducial 1 out"):
        _check_imaged(shown, cloud)
