import numpy as np
import pytest

from analytic import grid_xy
from octreg import fit_sphere
from sim.errors import UnknownNameError
from sim.eye import EyeSpec, model_eye, porcine, preset
from sim.oct.fan import PIVOT_DISTANCE, display_from_eye, eye_from_display_grid, pivot_position
from sim.synthetic import PairSettings, make_pair

BARE = dict(pit_depth=0.0, cup_depth=0.0, rim_height=0.0, vessel_height=0.0)


def test_bare_eye_is_a_sphere():
    eye = EyeSpec(name="bare", radius=9.356e-3, **BARE)
    p = eye.surface(grid_xy(5e-3, 21))
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), eye.radius, rtol=1e-15)
    assert (p[:, 2] < 0).all()                                   # bowl opening toward +z


def test_features_have_their_specified_size():
    eye = model_eye()
    assert eye.height(np.zeros((1, 2)))[0] == pytest.approx(-eye.pit_depth, rel=1e-3)
    assert eye.height(np.array([eye.onh]))[0] == pytest.approx(-eye.cup_depth, rel=0.01)
    fid = np.asarray(eye.fiducials_xy)
    top = eye.height(fid) - eye.height(fid, wires=False)
    np.testing.assert_allclose(top, 50e-6, rtol=1e-9)            # the top of a 50 µm wire


def test_presets_follow_seed_000():
    m, p = model_eye(), porcine()
    assert m.radius == 9.356e-3 and len(m.fiducials_xy) == 3 and len(m.wires) == 3
    assert all(abs(np.hypot(*np.subtract(w.end, w.start)) - 5e-3) < 1e-12 for w in m.wires)
    assert p.radius == 10.706e-3 and len(p.fiducials_xy) == 7 and p.pit_depth == 0.0
    assert p.fiducials_xy[0] == (0.0, 0.0) and p.fovea_is_wire
    with pytest.raises(UnknownNameError, match="model_eye"):
        preset("human")


def test_display_matches_the_small_angle_radius():
    """Parallel display of a sphere seen from a pivot h in front of its centre: R (R + h) / h."""
    for R in (9.356e-3, 10.706e-3):
        eye = EyeSpec(name="bare", radius=R, **BARE)
        _, disp = eye_from_display_grid(eye, grid_xy(0.5e-3, 21))
        h = PIVOT_DISTANCE - R
        assert fit_sphere(disp).radius == pytest.approx(R * (R + h) / h, rel=2e-3)


def test_traced_points_lie_on_the_surface_and_map_back():
    eye = model_eye()
    XY = grid_xy(4e-3, 41)
    p, disp = eye_from_display_grid(eye, XY)
    xy = -eye.radius * p[:, :2] / p[:, 2:3]
    np.testing.assert_allclose(np.linalg.norm(p, axis=1), eye.radius - eye.height(xy),
                               atol=1e-10)
    np.testing.assert_allclose(disp[:, :2], XY, atol=1e-12)
    np.testing.assert_allclose(display_from_eye(p, eye.radius), disp, atol=1e-15)
    assert pivot_position(eye.radius)[2] == pytest.approx(PIVOT_DISTANCE - eye.radius)


def test_pairs_are_reproducible_and_keep_truth_apart():
    s = PairSettings(iioct_spacing=200e-6, oct_grid=(64, 32))
    a = make_pair(model_eye(), np.random.default_rng(5), s)
    b = make_pair(model_eye(), np.random.default_rng(5), s)
    np.testing.assert_array_equal(a.target.points, b.target.points)
    np.testing.assert_array_equal(a.source.fiducials, b.source.fiducials)
    err = np.linalg.norm(a.target.fiducials - a.truth.fiducials_world, axis=1)
    assert 0 < err.max() < 6 * s.annotation_noise                # annotated, not exact
    c = make_pair(model_eye(), np.random.default_rng(6), s)
    assert not np.array_equal(a.target.points, c.target.points)


def test_ellipsoidal_eye():
    axes = (10.0e-3, 9.8e-3, 9.356e-3)
    eye = EyeSpec(name="ellipsoid", radius=axes[2], semi_axes=axes, **BARE)
    p = eye.surface(grid_xy(5e-3, 21))
    np.testing.assert_allclose(np.sum((p / np.array(axes)) ** 2, axis=1), 1.0, rtol=1e-12)
    np.testing.assert_allclose(eye.surface(np.zeros((1, 2)))[0], [0, 0, -axes[2]])
    pts, _ = eye_from_display_grid(eye, grid_xy(4e-3, 11))
    np.testing.assert_allclose(np.sum((pts / np.array(axes)) ** 2, axis=1), 1.0, rtol=1e-9)
