"""sim.oct: ray-cast OCT C-scans against closed forms, MuJoCo against Embree, seeded volumes."""

import dataclasses

import mujoco
import numpy as np
import pytest
from dm_control import mjcf

import sim  # noqa: F401  (headless rendering backend, before dm_control is used)
from analytic import rigid
from octreg import cscan_surface, fit_sphere, to_zup
from sim.eye import EyeSpec, model_eye, porcine
from sim.eye_model import eye_mjcf
from sim.oct.fan import eye_from_display_grid
from sim.oct import (SCANNER_PIVOT_DISTANCE, SURFACE_THRESHOLD, OctError, ScannerSpec,
                     cast_beams, paraxial_pivot, ray_capsule, refract, render_cscan, replace,
                     scanner_for_eye, threshold_margins)
from sim.oct.trace import BACKOFF

BARE = dict(pit_depth=0.0, cup_depth=0.0, rim_height=0.0, vessel_height=0.0)
SPHERE = EyeSpec(name="sphere", radius=9.356e-3, **BARE)
SMALL = dict(n_fast=64, n_slow=16, n_depth=1024)


def _physics(spec, closed_sky):
    return mjcf.Physics.from_mjcf_model(eye_mjcf(spec, closed_sky=closed_sky))


@pytest.fixture(scope="module")
def sphere_open():
    return _physics(SPHERE, False)


@pytest.fixture(scope="module")
def model_open():
    return _physics(model_eye(), False)


@pytest.fixture(scope="module")
def porcine_closed():
    return _physics(porcine(), True)


@pytest.fixture(scope="module")
def model_cscan(model_open):
    return render_cscan(model_open, scanner_for_eye(model_eye(), False),
                        np.random.default_rng(0))


@pytest.fixture(scope="module")
def porcine_cscan(porcine_closed):
    spec = porcine()
    return render_cscan(porcine_closed, scanner_for_eye(spec, True), np.random.default_rng(1),
                        anterior=spec.anterior)


def _far_sphere_hit(o, d, radius):
    b = np.einsum("ij,ij->i", o, d)
    return -b + np.sqrt(b * b - (np.einsum("ij,ij->i", o, o) - radius ** 2))


def _segmented_v(cscan):
    """(U, W) first-bright depth index (-1: none) as octreg segments it."""
    pts = cscan_surface(cscan.volume, cscan.voxel_size, SURFACE_THRESHOLD)
    idx = np.rint(pts / cscan.voxel_size).astype(int)
    v = np.full(cscan.truth.dist.shape, -1)
    v[idx[:, 0], idx[:, 2]] = idx[:, 1]
    return v


# --- Snell ------------------------------------------------------------------------------------

def test_snell_normal_incidence_passes_straight():
    d = np.array([[0.0, 0.0, -1.0]])
    for normal in (d, -d):
        t, tir = refract(d, normal, 1.0, 1.3771)
        np.testing.assert_allclose(t, d, atol=1e-15)
        assert not tir.any()


@pytest.mark.parametrize("n1, n2", [(1.0, 1.3771), (1.42, 1.336), (1.336, 1.0)])
def test_snell_law_holds_and_stays_in_the_plane(n1, n2):
    theta1 = np.deg2rad(np.linspace(1.0, 40.0, 9))
    d = np.column_stack([np.sin(theta1), np.zeros(9), -np.cos(theta1)])
    normal = np.tile([0.0, 0.0, 1.0], (9, 1))
    t, tir = refract(d, normal, n1, n2)
    ok = ~tir
    np.testing.assert_allclose(n1 * np.sin(theta1[ok]), n2 * np.hypot(t[ok, 0], t[ok, 1]),
                               atol=1e-12)
    np.testing.assert_allclose(t[ok, 1], 0.0, atol=1e-15)            # plane of incidence
    np.testing.assert_allclose(np.linalg.norm(t[ok], axis=1), 1.0, atol=1e-15)
    back, _ = refract(t[ok], normal[ok], n2, n1)                       # reversible
    np.testing.assert_allclose(back, d[ok], atol=1e-12)


def test_total_internal_reflection_is_flagged():
    critical = np.arcsin(1.0 / 1.42)
    theta1 = np.array([critical - 1e-6, critical + 1e-6, np.deg2rad(80.0)])
    d = np.column_stack([np.sin(theta1), np.zeros(3), -np.cos(theta1)])
    t, tir = refract(d, np.tile([0.0, 0.0, 1.0], (3, 1)), 1.42, 1.0)
    assert tir.tolist() == [False, True, True]
    assert np.isnan(t[1:]).all() and np.isfinite(t[0]).all()


# --- ray casting ------------------------------------------------------------------------------

@pytest.mark.parametrize("engine", ["mujoco", "embree"])
@pytest.mark.parametrize("law", ["fan", "telecentric"])
def test_open_sky_hits_equal_the_ray_sphere_intersection(sphere_open, engine, law):
    scanner = scanner_for_eye(SPHERE, False, scan_law=law, **SMALL)
    traced = cast_beams(sphere_open, scanner, engine=engine)
    o, d = scanner.rays_world()
    np.testing.assert_allclose(traced.dist, _far_sphere_hit(o, d, SPHERE.radius), atol=1e-6)
    np.testing.assert_allclose(traced.opl, traced.dist, rtol=0, atol=0)     # air, n = 1


def _frame_with_z(axis):
    """Rotation (3, 3) whose z column is ``axis``."""
    x = np.cross([1.0, 0.0, 0.0], axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


@pytest.mark.parametrize("half", [0.45e-3, 0.0])                      # capsule, sphere
def test_capsules_and_spheres_match_mujoco(half):
    rng = np.random.default_rng(3)
    centre, axis, r = np.array([0.2e-3, -0.1e-3, 0.3e-3]), np.array([0.6, 0.0, 0.8]), 0.2e-3
    a, b = centre - half * axis, centre + half * axis
    o = rng.normal(size=(400, 3))
    o = centre + 2e-3 * o / np.linalg.norm(o, axis=1, keepdims=True)    # outside, all around
    o[:4], d = centre + 2e-3 * axis, np.empty((400, 3))                 # four along the axis
    spread = half + 1.5 * r
    d[:] = centre + rng.uniform(-spread, spread, (400, 3)) - o
    d[:4] = -axis
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    R, size = _frame_with_z(axis), np.array([r, half, 0.0])
    kind = mujoco.mjtGeom.mjGEOM_CAPSULE if half else mujoco.mjtGeom.mjGEOM_SPHERE
    want = np.array([mujoco.mju_rayGeom(centre, R.ravel(), size, o[i], d[i], kind, None)
                     for i in range(len(o))])
    got = ray_capsule(o, d, a, b, r)
    assert 50 < (want >= 0).sum() < 390
    np.testing.assert_array_equal(np.isnan(got), want < 0)
    np.testing.assert_allclose(got[want >= 0], want[want >= 0], rtol=0, atol=1e-15)


@pytest.mark.parametrize("law", ["fan", "telecentric"])
def test_mujoco_and_embree_agree_open_sky_with_wires(model_open, law):
    scanner = scanner_for_eye(model_eye(), False, scan_law=law, n_fast=96, n_slow=24,
                              field=(4e-3, 4e-3))
    a = cast_beams(model_open, scanner, engine="mujoco")
    b = cast_beams(model_open, scanner, engine="embree")
    assert (a.geom > 0).sum() > 20                                    # wires are hit
    np.testing.assert_array_equal(a.geom, b.geom)
    np.testing.assert_allclose(a.dist, b.dist, rtol=0, atol=1e-9)


def test_mujoco_and_embree_agree_through_the_optics(porcine_closed):
    spec = porcine()
    scanner = scanner_for_eye(spec, True, n_fast=48, n_slow=24)
    a = cast_beams(porcine_closed, scanner, spec.anterior, engine="mujoco", normals="facet")
    b = cast_beams(porcine_closed, scanner, spec.anterior, engine="embree", normals="facet")
    assert np.isfinite(a.dist).all()
    np.testing.assert_array_equal(a.geom, b.geom)
    np.testing.assert_allclose(a.dist, b.dist, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a.opl, b.opl, rtol=0, atol=1e-9)
    with pytest.raises(OctError, match="expected normals='facet'"):
        cast_beams(porcine_closed, scanner, spec.anterior, engine="mujoco", normals="smooth")


def _exact_closed_sky(spec, o, d):
    """Independent trace through exact spherical surfaces: hits (N, 3), OPL (N,) [m]."""
    apex = spec.anterior.axial_length - spec.radius
    o, opl = o - BACKOFF * d, np.full(len(o), -BACKOFF)
    for _, depth, radius, _, n1, n2 in spec.anterior.surfaces():
        c = np.array([0.0, 0.0, apex - depth - radius])
        b = np.einsum("ij,ij->i", o - c, d)
        disc = np.sqrt(b * b - (np.einsum("ij,ij->i", o - c, o - c) - radius ** 2))
        t = -b - disc if radius > 0 else -b + disc                  # the cap facing the cornea
        o, opl = o + t[:, None] * d, opl + n1 * t
        d, _ = refract(d, (o - c) / abs(radius), n1, n2)
    t = _far_sphere_hit(o, d, spec.radius)
    return o + t[:, None] * d, opl + spec.anterior.n_vitreous * t


def test_refraction_through_the_meshes_matches_exact_spheres():
    spec = dataclasses.replace(porcine(), wires=(), fiducials_xy=(), **BARE)
    scanner = scanner_for_eye(spec, True, n_fast=64, n_slow=64)
    traced = cast_beams(_physics(spec, True), scanner, spec.anterior)
    hits, opl = _exact_closed_sky(spec, *scanner.rays_world())
    assert np.median(np.linalg.norm(traced.hit - hits, axis=1)) < 5e-6
    assert np.abs(traced.opl - opl).max() < 0.25 * scanner.pixel_opl


def test_paraxial_pivot_is_the_conjugate_of_the_vitreous_pivot():
    spec = dataclasses.replace(porcine(), **BARE)
    depth, magnification = paraxial_pivot(spec.anterior, SCANNER_PIVOT_DISTANCE)
    scanner = scanner_for_eye(spec, True, n_fast=2, n_slow=2, field=(2e-6, 2e-6))
    assert scanner.T_world_scanner[2, 3] == pytest.approx(
        spec.anterior.axial_length - spec.radius - depth, abs=1e-15)
    o, d = scanner.rays_world()
    apex = spec.anterior.axial_length - spec.radius
    for _, depth_k, radius, _, n1, n2 in spec.anterior.surfaces():     # exact, small angles
        c = np.array([0.0, 0.0, apex - depth_k - radius])
        b = np.einsum("ij,ij->i", o - c, d)
        disc = np.sqrt(b * b - (np.einsum("ij,ij->i", o - c, o - c) - radius ** 2))
        o = o + ((-b - disc) if radius > 0 else (-b + disc))[:, None] * d
        d_new, _ = refract(d, (o - c) / abs(radius), n1, n2)
        d = d_new
    s = -o[:, 0] / d[:, 0]
    np.testing.assert_allclose(o[:, 2] + s * d[:, 2], SCANNER_PIVOT_DISTANCE - spec.radius,
                               atol=1e-8)
    theta_air = abs(scanner.positions()[0][0]) / scanner.scan_length
    assert np.arctan2(abs(d[0, 0]), -d[0, 2]) / theta_air == pytest.approx(magnification,
                                                                           rel=1e-6)


def test_beams_outside_the_apertures_give_empty_ascans(porcine_closed):
    spec = porcine()
    scanner = scanner_for_eye(spec, True, n_fast=32, n_slow=8, field=(40e-3, 2e-3))  # 72 deg
    cscan = render_cscan(porcine_closed, scanner, np.random.default_rng(0), spec.anterior)
    stopped = np.isnan(cscan.truth.origin[..., 0])
    assert stopped[0].all() and stopped[-1].all() and not stopped[16].any()
    assert (cscan.truth.geom[stopped] == -1).all()
    assert (_segmented_v(cscan)[stopped] == -1).all()


# --- display ----------------------------------------------------------------------------------

def test_open_sky_display_agrees_with_the_closed_form_fan_scan(sphere_open):
    scanner = scanner_for_eye(SPHERE, False, n_fast=128, n_slow=32)
    cscan = render_cscan(sphere_open, scanner, np.random.default_rng(2))
    X, Y = scanner.positions()
    XY = np.stack(np.meshgrid(X, Y, indexing="ij"), axis=-1).reshape(-1, 2)
    _, disp = eye_from_display_grid(SPHERE, XY, SCANNER_PIVOT_DISTANCE)
    zup = to_zup(cscan_surface(cscan.volume, cscan.voxel_size, SURFACE_THRESHOLD))
    assert len(zup) == len(XY)
    # same A-scan order (u major); constant offsets: corner origin and the zero delay
    np.testing.assert_allclose(zup[:, :2], XY - XY[0], atol=1e-12)
    offset = cscan.truth.zero_delay - SCANNER_PIVOT_DISTANCE
    assert np.abs(zup[:, 2] - (disp[:, 2] + offset)).max() <= cscan.voxel_size[1]


@pytest.mark.parametrize("which, seed_radius", [("model", 20.6e-3), ("porcine", 28.8e-3)])
def test_apparent_radius_at_the_anatomical_pivot(model_cscan, porcine_cscan, which,
                                                 seed_radius):
    cscan = model_cscan if which == "model" else porcine_cscan
    pts = to_zup(cscan_surface(cscan.volume, cscan.voxel_size, SURFACE_THRESHOLD))
    assert fit_sphere(pts).radius == pytest.approx(seed_radius, rel=0.05)


@pytest.mark.parametrize("which", ["model", "porcine"])
def test_volume_segments_back_to_the_ray_cast_surface(model_cscan, porcine_cscan, which):
    cscan = model_cscan if which == "model" else porcine_cscan
    assert cscan.volume.shape == (512, 1024, 128) and cscan.volume.dtype == np.uint8
    v_true = cscan.truth.surface_v
    inside = np.isfinite(v_true) & (np.rint(v_true) >= 0) & (np.rint(v_true) < 1024)
    v = _segmented_v(cscan)
    assert inside.all() and (v[inside] >= 0).all()
    assert np.abs(v[inside] - v_true[inside]).max() <= 1.0


def test_corners_leaving_the_window_are_empty(model_open):
    scanner = scanner_for_eye(model_eye(), False, depth_range=0.8e-3, surface_depth=0.6e-3,
                              **SMALL)
    cscan = render_cscan(model_open, scanner, np.random.default_rng(0))
    v_true = np.rint(cscan.truth.surface_v)
    outside = v_true < 0
    assert outside[0, 0] and outside[-1, -1] and not outside[32, 8]
    v = _segmented_v(cscan)
    assert (v[outside] == -1).all() and (v[~outside] == v_true[~outside]).all()


def test_default_noise_never_crosses_the_threshold():
    floor, surface = threshold_margins(ScannerSpec().snr_db, ScannerSpec().speckle_looks)
    assert floor < SURFACE_THRESHOLD <= surface


def test_same_seed_same_volume_other_seed_other_noise(model_open):
    scanner = scanner_for_eye(model_eye(), False, **SMALL)
    a, b, c = (render_cscan(model_open, scanner, np.random.default_rng(s)) for s in (5, 5, 6))
    assert a.volume.tobytes() == b.volume.tobytes()
    assert (a.volume != c.volume).mean() > 0.5
    np.testing.assert_array_equal(a.truth.dist, c.truth.dist)      # geometry is not random


# --- truth ------------------------------------------------------------------------------------

def test_truth_maps_image_and_world_along_the_ascans(porcine_cscan):
    truth = porcine_cscan.truth
    hits, surf = truth.hits_world.reshape(-1, 3), truth.surface_oct().reshape(-1, 3)
    U, W = truth.dist.shape
    interior = np.flatnonzero((np.arange(U)[:, None] < U - 1) & (np.arange(W) < W - 1))
    pick = np.random.default_rng(0).choice(interior, 500, replace=False)
    np.testing.assert_allclose(truth.image_to_world(surf[pick]), hits[pick], atol=1e-9)
    np.testing.assert_allclose(truth.world_to_image(hits[pick]), surf[pick], atol=1e-9)
    between = surf[pick] + np.array([0.37, 40.0, 0.61]) * truth.voxel_size    # off-grid, deeper
    np.testing.assert_allclose(truth.world_to_image(truth.image_to_world(between)), between,
                               atol=1e-9)
    assert np.isnan(truth.world_to_image(np.array([[0.05, 0.0, 0.0]]))).all()


def test_telecentric_image_is_the_rigid_oct_frame(sphere_open):
    T_world_scanner = rigid([0.05, -0.03, 0.4], [0.3e-3, -0.2e-3, 8.0e-3])
    scanner = ScannerSpec(T_world_scanner=T_world_scanner, scan_law="telecentric",
                          n_display=1.0, field=(6e-3, 6e-3), **SMALL)
    cscan = render_cscan(sphere_open, scanner, np.random.default_rng(0))
    T = cscan.truth.T_world_oct
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    surf = cscan.truth.surface_oct().reshape(-1, 3)
    np.testing.assert_allclose(surf @ T[:3, :3].T + T[:3, 3],
                               cscan.truth.hits_world.reshape(-1, 3), atol=1e-12)


def test_bad_settings_name_what_was_expected():
    with pytest.raises(OctError, match="scan_law: expected one of"):
        ScannerSpec(scan_law="spiral")
    with pytest.raises(OctError, match="expected a rigid transform"):
        ScannerSpec(T_world_scanner=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(OctError, match="n_fast: expected an integer >= 2"):
        replace(ScannerSpec(), n_fast=1)
    with pytest.raises(OctError, match="engine: expected one of"):
        cast_beams(None, ScannerSpec(), engine="optix")
