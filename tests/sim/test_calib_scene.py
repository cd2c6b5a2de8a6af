"""sim.calib_*: seed 001's calibration scenes (SHER + needle, OCT, target board / open-sky
retina) against MuJoCo, closed forms and their own ground truth."""

import mujoco
import numpy as np
import pytest
from scipy.optimize import brentq

import sim  # noqa: F401  (headless rendering backend, before dm_control is used)
from sim.calibration.board import TargetBoardSpec, board_mesh, hole_centres
from sim.calibration.render import image_at, render_calibration
from sim.calibration.scene import (TARGET_CENTER, VISIBLE_GROUPS, CalibSceneSpec,
                                   build_calibration_scene, encoder_tip)
from sim.calibration.truth import board_truth, tip_truth
from sim.errors import UnknownNameError
from sim.oct import SURFACE_THRESHOLD, MujocoCaster, replace
from sim.oct.cast import EmbreeCaster, _primitive_hit
from sim.oct.volume import METAL_BAND

SMALL = dict(n_fast=64, n_slow=64)
RETINA_DEPTH = 150e-6                     # [m] tip site under the ILM in the retina shot


@pytest.fixture(scope="module")
def board():
    return build_calibration_scene("board")


@pytest.fixture(scope="module")
def retina():
    return build_calibration_scene("retina")


@pytest.fixture(scope="module")
def board_shot(board):
    goal = board.volume_center + [0.21e-3, 0.17e-3, 0.05e-3]
    cscan, servo = image_at(board, goal, np.random.default_rng(1))
    return goal, cscan, servo, tip_truth(board, cscan)


@pytest.fixture(scope="module")
def retina_shot(retina):
    goal = TARGET_CENTER + [0.12e-3, 0.07e-3, -RETINA_DEPTH]
    cscan, servo = image_at(retina, goal, np.random.default_rng(2))
    return goal, cscan, servo, tip_truth(retina, cscan)


# --- scenes and ray casting -------------------------------------------------------------------

@pytest.mark.parametrize("target", ["board", "retina"])
def test_scenes_compile_and_step_without_warnings(target, board, retina):
    scene = board if target == "board" else retina
    m, d = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(0)
    d.qpos[scene.rig.qpos_adr] = scene.q_home
    for _ in range(10):                                   # 1 s of seeded random stage control
        d.ctrl[scene.rig.actuator_ids] = scene.q_home + np.r_[rng.uniform(-2e-3, 2e-3, 3), 0, 0]
        mujoco.mj_step(m, d, nstep=100)
    assert all(d.warning[i].number == 0 for i in range(len(d.warning)))
    assert np.isfinite(d.qpos).all()
    assert (m.opt.timestep, m.opt.integrator) == (1e-3, mujoco.mjtIntegrator.mjINT_IMPLICITFAST)


def test_unknown_target_names_the_choices():
    with pytest.raises(UnknownNameError, match=r"expected one of \['board', 'retina'\]"):
        build_calibration_scene("phantom")


def _frame_with_z(axis):
    x = np.cross([1.0, 0.0, 0.0], axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(axis, x), axis])


@pytest.mark.parametrize("kind, size", [(mujoco.mjtGeom.mjGEOM_CYLINDER, [0.2e-3, 0.45e-3, 0]),
                                        (mujoco.mjtGeom.mjGEOM_BOX, [0.2e-3, 0.3e-3, 0.45e-3])])
def test_cylinders_and_boxes_match_mujoco(kind, size):
    rng = np.random.default_rng(4)
    centre, axis, n = np.array([0.2e-3, -0.1e-3, 0.3e-3]), np.array([0.6, 0.0, 0.8]), 1000
    R, size = _frame_with_z(axis), np.array(size)
    o = rng.normal(size=(n, 3))
    o = centre + 2e-3 * o / np.linalg.norm(o, axis=1, keepdims=True)    # outside, all around
    o[:8] = centre + 2e-3 * axis + rng.uniform(-0.1e-3, 0.1e-3, (8, 3))  # along the axis
    d = centre + rng.uniform(-0.6e-3, 0.6e-3, (n, 3)) - o
    d[:8] = -axis
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    want = np.array([mujoco.mju_rayGeom(centre, R.ravel(), size, o[i], d[i], kind, None)
                     for i in range(n)])
    got = _primitive_hit(int(kind), o, d, np.tile(centre, (n, 1)), np.tile(R, (n, 1, 1)),
                         np.tile(size, (n, 1)))
    assert 100 < (want >= 0).sum() < n - 100 and (want[:8] >= 0).sum() >= 4
    np.testing.assert_array_equal(np.isnan(got), want < 0)
    np.testing.assert_allclose(got[want >= 0], want[want >= 0], rtol=0, atol=1e-9)


@pytest.mark.parametrize("target", ["board", "retina"])
def test_embree_sees_what_mj_ray_sees_in_the_visible_groups(target, board, retina):
    scene = board if target == "board" else retina
    scanner = replace(scene.scanner, field=(0.8e-3, 0.8e-3), n_fast=48, n_slow=24)
    o, d = scanner.rays_world()
    a = MujocoCaster(scene.model, scene.data).cast_group(VISIBLE_GROUPS, o, d)
    b = EmbreeCaster(scene.model, scene.data).cast_group(VISIBLE_GROUPS, o, d)
    assert np.isin(a[1], scene.needle_geoms).sum() > 20                  # the needle is hit
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[0], b[0], rtol=0, atol=1e-9)


def test_board_mesh_is_closed_with_the_holes_of_the_spec():
    spec = TargetBoardSpec()
    mesh = board_mesh(spec)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    polygon = 0.5 * spec.segments * spec.hole_radius ** 2 * np.sin(2 * np.pi / spec.segments)
    plate = np.prod(spec.size) - np.prod(spec.holes) * polygon
    assert mesh.volume == pytest.approx(plate * spec.thickness, rel=1e-9)
    centres = hole_centres(spec)
    assert len(centres) == 81 and np.allclose(np.diff(np.unique(centres[:, 0])), 605e-6)
    top = mesh.vertices[mesh.vertices[:, 2] == 0, :2]
    gap = np.min(np.linalg.norm(top[:, None] - centres[None, :, :2], axis=2), axis=1)
    assert gap.min() == pytest.approx(117e-6, abs=1e-12)


# --- motion and truth ---------------------------------------------------------------------------

def test_servo_reaches_the_target_and_the_truth_is_consistent(board, board_shot):
    goal, cscan, servo, tip = board_shot
    assert servo.error < 1e-6 and np.linalg.norm(tip.world - goal) < 5e-6
    np.testing.assert_allclose(tip.world, servo.truth_position, atol=1e-12)
    np.testing.assert_allclose(encoder_tip(board, servo), tip.base, atol=5e-6)
    T = cscan.truth.T_world_oct
    np.testing.assert_allclose(T, board.T_world_oct, atol=1e-15)
    np.testing.assert_allclose(board.T_base_oct, np.linalg.inv(board.T_world_base) @ T)
    np.testing.assert_allclose(tip.oct, np.linalg.solve(T, np.r_[tip.world, 1])[:3])
    assert np.linalg.norm(tip.displayed - tip.oct) < 3e-6                # a small fan
    assert tip.axis @ [0, 0, -1] == pytest.approx(np.sqrt(0.5))          # 45 deg, downward
    assert np.linalg.norm(tip.top_world - tip.world) == pytest.approx(40e-6)


def test_fan_shows_the_flat_board_sagging_by_the_closed_form(board, board_shot):
    truth, scanner, L = board_shot[1].truth, board.scanner, board.spec.scan_length
    on_board = truth.geom == board.model.geom("target_board/board").id
    wall = np.abs(truth.hits_world[..., 2] - TARGET_CENTER[2]) > 1e-9     # inside the holes
    assert 0 < (on_board & wall).mean() < 0.01
    on_board &= ~wall
    X, Y = np.meshgrid(*scanner.positions(), indexing="ij")
    opl = L * np.sqrt(1 + np.tan(X / L) ** 2 + np.tan(Y / L) ** 2)     # pivot L above the plane
    shown = truth.surface_v * scanner.pixel_opl + scanner.zero_delay
    assert on_board.mean() > 0.5
    np.testing.assert_allclose(shown[on_board], opl[on_board], rtol=0, atol=1e-9)
    sag = (opl[on_board].max() - opl[on_board].min())
    assert sag == pytest.approx((X ** 2 + Y ** 2).max() / (2 * L), rel=0.05)   # ~15 um


def test_telecentric_board_is_displayed_in_the_rigid_oct_frame():
    scene = build_calibration_scene("board", CalibSceneSpec(scan_law="telecentric"))
    cscan = render_calibration(scene, np.random.default_rng(0), replace(scene.scanner, **SMALL))
    holes = board_truth(scene, cscan)
    inside = np.isfinite(holes.displayed[:, 0])
    assert inside.sum() >= 9
    np.testing.assert_allclose(holes.displayed[inside], holes.oct[inside], atol=1e-9)


# --- the needle in the volume -------------------------------------------------------------------

def _far_end(bscan_top: dict[int, float], count: int = 40) -> np.ndarray:
    """(u, v) the needle's far end from its top edge {u: v} in one B-scan: the last A-scan
    plus half a spacing, on the straight line fitted through the last ``count`` A-scans."""
    u = np.array(sorted(bscan_top))[-count:]
    v = np.array([bscan_top[k] for k in u])
    slope, icpt = np.polyfit(u, v, 1)
    return np.array([u[-1] + 0.5, slope * (u[-1] + 0.5) + icpt])


def test_needle_far_end_is_at_the_displayed_tip(board_shot):
    _, cscan, _, tip = board_shot
    bright = cscan.volume >= SURFACE_THRESHOLD
    first = np.where(bright.any(axis=1), bright.argmax(axis=1), -1)          # (U, W)
    board_v = np.bincount(first[first >= 0]).argmax()                        # most A-scans
    needle = (first >= 0) & (first < board_v - 15)
    u_far = np.flatnonzero(needle.any(axis=1))[-1]
    w_far = np.flatnonzero(needle[u_far]).mean()
    w = int(round(w_far))
    end = _far_end({u: first[u, w] for u in np.flatnonzero(needle[:, w])})
    want = tip.top_displayed / cscan.voxel_size
    assert abs(end[0] - want[0]) <= 2 and abs(end[1] - want[1]) <= 2
    assert abs(w_far - want[2]) <= 2


def test_board_holes_are_dark_at_their_true_centres(board, board_shot):
    _, cscan, _, _ = board_shot
    holes = board_truth(board, cscan)
    vox = cscan.voxel_size
    bright = (cscan.volume >= SURFACE_THRESHOLD).any(axis=1)                 # (U, W)
    shadow = np.isin(cscan.truth.geom, board.needle_geoms)
    U, W = np.meshgrid(np.arange(bright.shape[0]), np.arange(bright.shape[1]), indexing="ij")
    checked = 0
    for centre in holes.displayed[np.isfinite(holes.displayed[:, 0])]:
        r = np.hypot(U * vox[0] - centre[0], W * vox[2] - centre[2])
        disc, ring = r < 0.7 * 117e-6, (r > 1.3 * 117e-6) & (r < 250e-6)
        if shadow[r < 300e-6].any():
            continue
        assert not bright[disc].any() and disc.sum() > 5
        assert bright[ring].all()
        checked += 1
    assert checked >= 12


def test_retina_tip_under_the_ilm_is_displayed_deeper_by_n(retina, retina_shot):
    goal, cscan, _, tip = retina_shot
    n, L, scanner = retina.n_tissue, retina.spec.scan_length, retina.scanner
    d = tip.depth_below_ilm
    assert abs(d - RETINA_DEPTH) < 5e-6
    # Snell at the flat ILM for the beam from the pivot through the tip, Fermat's path
    rho = np.hypot(*(tip.world[:2] - scanner.T_world_scanner[:2, 3]))
    theta = brentq(lambda a: L * np.tan(a) + d * np.tan(np.arcsin(np.sin(a) / n)) - rho,
                   0.0, 0.1, xtol=1e-15)
    theta_t = np.arcsin(np.sin(theta) / n)
    opl_ilm, opl_tip = L / np.cos(theta), L / np.cos(theta) + n * d / np.cos(theta_t)
    dv = scanner.voxel_size[1]
    assert tip.displayed[1] == pytest.approx(opl_tip - scanner.zero_delay, abs=1e-9)
    shown = tip.displayed[1] - (opl_ilm - scanner.zero_delay)
    assert shown == pytest.approx(n * d, abs=0.5e-6) and shown - d > 40e-6
    # in the image: the far end of the needle under the ILM, its depth under the imaged ILM
    first, deepest = _first_and_deepest(cscan.volume)
    ilm = np.median(first[first > 0])               # the ILM sags by the fan, ~4 px at the edge
    band = int(np.ceil(METAL_BAND / scanner.pixel_opl)) - 1
    under = (deepest > ilm - 10 + band) & (deepest < ilm + 0.8 * 242e-6 * n / dv)  # ~above RPE
    u_far = np.flatnonzero(under.any(axis=1))[-1]
    w_far = np.flatnonzero(under[u_far]).mean()
    w = int(round(w_far))
    end = _far_end({u: deepest[u, w] - band for u in np.flatnonzero(under[:, w])}, 12)
    ilm_v = np.median(first[u_far + 2:u_far + 12, w])                  # the ILM beside the tip
    want = tip.top_displayed / cscan.voxel_size
    assert abs(end[0] - want[0]) <= 2 and abs(end[1] - want[1]) <= 2 and abs(w_far - want[2]) <= 2
    d_top = d - (tip.top_world[2] - tip.world[2])
    assert (end[1] - ilm_v) * dv == pytest.approx(n * d_top, abs=2 * dv)
    assert (end[1] - ilm_v) * dv - d_top > 8 * dv                       # not the physical depth


def _first_and_deepest(volume):
    """(U, W) first and deepest bright voxel of each A-scan (-1: none)."""
    bright = volume >= SURFACE_THRESHOLD
    any_ = bright.any(axis=1)
    first = np.where(any_, bright.argmax(axis=1), -1)
    deepest = np.where(any_, volume.shape[1] - 1 - bright[:, ::-1].argmax(axis=1), -1)
    return first, deepest


@pytest.mark.parametrize("target", ["board", "retina"])
def test_same_seed_same_volume_other_seed_other_noise(target, board_shot, retina_shot, board,
                                                      retina):
    scene = board if target == "board" else retina
    scanner = replace(scene.scanner, **SMALL)
    a, b, c = (render_calibration(scene, np.random.default_rng(s), scanner) for s in (5, 5, 6))
    assert a.volume.tobytes() == b.volume.tobytes()
    assert (a.volume != c.volume).mean() > 0.5
    np.testing.assert_array_equal(a.truth.dist, c.truth.dist)          # geometry is not random


def test_the_needle_reaches_every_corner_of_the_volume(board):
    extent = np.array([board.scanner.field[0], board.scanner.depth_range, board.scanner.field[1]])
    corners = np.array(np.meshgrid(*[[0.0, 1.0]] * 3, indexing="ij")).reshape(3, -1).T * extent
    T_base_oct, kin = board.T_base_oct, board.rig.kin
    for p in corners @ T_base_oct[:3, :3].T + T_base_oct[:3, 3]:
        q = kin.solve_ik(p, board.q_home, joints=board.rig.spec.ik_joints).q
        assert np.all(np.abs(q[:3]) < 10e-3) and np.allclose(q[3:], board.q_home[3:])


@pytest.mark.parametrize("radius", [np.inf, 12e-3])                      # flat, eye cup
def test_beams_bend_by_snell_at_the_ilm(radius):
    from sim.calibration.retina import RetinaPatchSpec
    spec = CalibSceneSpec(retina=RetinaPatchSpec(radius=radius))
    scene = build_calibration_scene("retina", spec)
    cscan = render_calibration(scene, np.random.default_rng(0), replace(scene.scanner, **SMALL))
    air, tissue = cscan.truth, cscan.tissue
    local = tissue.origin.reshape(-1, 3) - TARGET_CENTER                  # patch frame, no yaw
    chord = 0.0 if np.isinf(radius) else scene.spec.retina.spacing ** 2 / (3 * radius)
    np.testing.assert_allclose(local[:, 2], scene.spec.retina.height(local[:, :2]),
                               atol=chord + 1e-12)                      # facets of the mesh
    normal = scene.spec.retina.normal(local[:, :2])
    d_air, d_tis = air.direction.reshape(-1, 3), tissue.direction.reshape(-1, 3)
    sin_air = np.linalg.norm(np.cross(d_air, normal), axis=1)
    sin_tis = np.linalg.norm(np.cross(d_tis, normal), axis=1)
    tol = 1e-12 if np.isinf(radius) else 1e-5              # smooth mesh normals vs the sphere
    np.testing.assert_allclose(sin_air, scene.n_tissue * sin_tis, rtol=0, atol=tol)
    coplanar = np.einsum("ij,ij->i", np.cross(d_air, normal), d_tis)
    assert np.abs(coplanar).max() < tol
    assert (sin_air.max() > 0.05) == (radius < 1)                    # the cup tilts the ILM
    np.testing.assert_allclose(tissue.opl0.ravel(), np.linalg.norm(
        tissue.origin.reshape(-1, 3) - air.origin.reshape(-1, 3), axis=1), atol=1e-12)


def test_scanner_placement_goes_through_the_scene_spec():
    """A fan length passed as a scanner override would leave the pivot where it was."""
    from sim.calibration.scene import CalibSceneSpec, build_calibration_scene
    from sim.oct.spec import OctError

    with pytest.raises(OctError, match="CalibSceneSpec"):
        build_calibration_scene("board", scan_length=10e-3)
    scene = build_calibration_scene("board", CalibSceneSpec(scan_length=20e-3), n_fast=64,
                                    n_slow=64, n_depth=128)
    pivot = scene.scanner.T_world_scanner[:3, 3]
    assert pivot[2] - scene.T_world_target[2, 3] == pytest.approx(20e-3)
