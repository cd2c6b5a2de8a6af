"""Targeting's parts on closed-form cases: the sites, the pick, the aims, the judged reach and
the error budget's arithmetic (the end-to-end runs: test_targeting_run.py)."""

from types import SimpleNamespace

import numpy as np
import pytest

from octreg.segmentation import to_zup
from scenarios.errors import ScenarioError
from scenarios.schema import load, parse
from scenarios.shipped import TARGETING_FILES
from scenarios.targeting import budget
from scenarios.targeting.aim import aims_of
from scenarios.targeting.evaluate import site_row, summary
from scenarios.targeting.pick import pick
from scenarios.targeting.reach import Reach
from scenarios.targeting.schema import default_sites
from scenarios.targeting.sites import intended, rcm_axes
from scenarios.targeting.specs import resolve
from sim.eye import model_eye, porcine
from sim.frames import apply
from sim.scene import build_scene

SHIPPED = sorted(TARGETING_FILES.glob("*.toml"))


def _segment_distance(p, a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    t = np.clip((p - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=1)


@pytest.mark.parametrize("eye", [model_eye(), porcine()], ids=["model_eye", "porcine"])
def test_default_sites_are_clear_of_every_wire_and_the_fovea(eye):
    xy = np.array([[s.x_mm, s.y_mm] for s in default_sites()]) * 1e-3
    for w in eye.wires:
        assert _segment_distance(xy, w.start, w.end).min() >= 0.25e-3
    assert np.allclose(np.linalg.norm(xy, axis=1), 1.2e-3)


def test_the_shipped_files_are_targeting_scenarios_of_both_eyes():
    scns = [load(f) for f in SHIPPED]
    assert sorted(s.eye.preset for s in scns) == ["model_eye", "porcine"]
    for s in scns:
        assert s.kind == "targeting" and len(s.targeting.sites) == 6
        assert s.robot.name == ("sher" if s.eye.preset == "model_eye" else "rcm4dof")


def _data(**targeting):
    return {"name": "t", "kind": "targeting", "eye": {"preset": "model_eye"},
            "robot": {"name": "sher"}, "trajectory": {"name": "T3", "spacing": "S2",
                                                      "source": "acquired"},
            "evaluation": {"reference": "trajectory"}, "targeting": targeting}


def test_bad_sites_are_refused_with_what_was_expected():
    with pytest.raises(ScenarioError, match="distinct names"):
        parse(_data(sites=[{"name": "a", "x_mm": 0, "y_mm": 1},
                           {"name": "a", "x_mm": 1, "y_mm": 0}]))
    with pytest.raises(ScenarioError, match=r"targeting\.sites\.0\.x_mm.*less than or equal"):
        parse(_data(sites=[{"name": "a", "x_mm": 7.0, "y_mm": 0}]))
    with pytest.raises(ScenarioError, match="unknown key"):
        parse(_data(sites=[{"name": "a", "x_mm": 0, "y_mm": 0, "standof_mm": 1}]))
    with pytest.raises(ScenarioError, match="'measured' or 'exact'"):
        parse(_data(registration="perfect"))


def test_units_are_converted_once():
    spec = resolve(parse(_data(sites=[{"name": "a", "x_mm": 1.5, "y_mm": -0.5,
                                       "standoff_mm": 0.8}], pick_noise_um=30.0)))
    assert spec.sites == (("a", 1.5e-3, -0.5e-3, 0.8e-3),)
    assert spec.pick_noise == pytest.approx(30e-6) and spec.speed == pytest.approx(1e-3)


def _cloud():
    """A 10 x 5 A-scan OCT cloud, surface at v = 100 + u, voxels 10 x 2 x 100 µm."""
    u, w = np.meshgrid(np.arange(10), np.arange(5), indexing="ij")
    pixels = np.column_stack([u.ravel(), 100 + u.ravel(), w.ravel()])
    voxel = np.array([10e-6, 2e-6, 100e-6])
    return SimpleNamespace(pixels=pixels, points=to_zup(pixels * voxel),
                           cscan=SimpleNamespace(voxel_size=voxel))


def test_a_click_snaps_to_the_nearest_segmented_a_scan():
    cloud, scale = _cloud(), np.array([1.1, 0.9, 1.0])
    shown = np.array([[31e-6, 0.0, 240e-6], [0.0, 0.0, 0.0]])       # u 3.1 px, w 2.4 px
    picks = pick(cloud, scale, shown, np.random.default_rng(0), 0.0)
    assert picks.pixels.tolist() == [[3, 103, 2], [0, 100, 0]]
    assert np.allclose(picks.points, cloud.points[picks.index] * scale)


def test_clicks_spread_by_the_pick_noise_and_a_site_outside_the_field_is_refused():
    cloud = _cloud()
    shown = np.tile([[45e-6, 0.0, 200e-6]], (4000, 1))
    picks = pick(cloud, np.ones(3), shown, np.random.default_rng(1), 25e-6)
    assert np.std(picks.clicks - shown[:, [0, 2]], axis=0) == pytest.approx([25e-6] * 2,
                                                                            rel=0.05)
    with pytest.raises(ScenarioError, match="outside the diagnostic OCT's field"):
        pick(cloud, np.ones(3), np.array([[np.nan] * 3]), np.random.default_rng(0), 0.0)


def test_aims_lie_on_the_axis_short_of_the_mapped_point():
    mapped = np.array([[1e-3, 2e-3, -9e-3], [0.0, 0.0, -10e-3]])
    axes = rcm_axes(mapped, np.array([0.0, 5e-3, 2e-3]))
    a = aims_of(mapped, axes, np.array([1e-3, 0.5e-3]), 2e-3)
    assert np.allclose(np.linalg.norm(axes, axis=1), 1.0)
    assert np.allclose(np.linalg.norm(mapped - a.aims, axis=1), [1e-3, 0.5e-3])
    assert np.allclose(np.linalg.norm(mapped - a.pre, axis=1), [3e-3, 2.5e-3])
    assert np.allclose(np.cross(a.pre - mapped, axes), 0.0, atol=1e-15)
    assert np.allclose(intended(mapped, axes, np.zeros(2)), mapped)


@pytest.fixture(scope="module")
def scene():
    return build_scene(model_eye(), "sher", closed_sky=False)


def _track(scene, xy, depths):
    """A vertical probe track over the retina point at xy, its tip at the given heights
    [m] above it (negative: inside)."""
    site = apply(scene.T_world_eye, scene.eye.surface(np.array([xy]), wires=False))[0]
    down = np.array([0.0, 0.0, -1.0])
    return site, down, site - np.asarray(depths)[:, None] * down


def test_a_reach_is_judged_by_its_error_parts_and_its_margin(scene):
    site, axis, _ = _track(scene, (2.0e-3, 2.5e-3), [0.0])
    target = intended(site[None], axis[None], np.array([1e-3]))[0]
    side = np.cross(axis, [1.0, 0.0, 0.0])
    stop = target + 10e-6 * axis + 20e-6 * side
    track = np.vstack([target - 2e-3 * axis, stop])
    row = site_row(scene, Reach(track, np.tile(axis, (2, 1)), stop, 3.0), target, axis)
    assert row["axial_um"] == pytest.approx(10.0) and row["lateral_um"] == pytest.approx(20.0)
    assert row["error_um"] == pytest.approx(np.hypot(10.0, 20.0))
    assert not row["touched"] and row["min_margin_um"] == row["margin_um"]
    # the end face 0.99 mm above the retina, its rim lower on the sloped bowl
    assert 850.0 < row["margin_um"] < 990.0


def test_a_reach_into_the_retina_is_a_touch(scene):
    site, axis, track = _track(scene, (2.0e-3, 2.5e-3), [1e-3, 0.2e-3, -50e-6])
    row = site_row(scene, Reach(track, np.tile(axis, (3, 1)), track[-1], 1.0), site, axis)
    assert row["touched"] and "retina" in row["touched_parts"]
    assert -250.0 < row["min_margin_um"] < -50.0 * 0.95
    assert row["axial_um"] == pytest.approx(50.0)
    s = summary([row | {"mapping_error_um": 1.0}, row | {"touched": False, "error_um": 0.0,
                                                        "mapping_error_um": 3.0}])
    assert s["n_touched"] == 1 and s["targeting_error_um"] == pytest.approx(25.0)
    assert s["site_mapping_error_um"] == pytest.approx(2.0)


def test_a_click_over_no_segmented_surface_is_refused():
    cloud = _cloud()
    keep = cloud.pixels[:, 0] < 5                                  # no surface for u >= 5
    holed = SimpleNamespace(pixels=cloud.pixels[keep], points=cloud.points[keep],
                            cscan=cloud.cscan)
    pick(holed, np.ones(3), np.array([[40e-6, 0.0, 200e-6]]), np.random.default_rng(0), 0.0)
    with pytest.raises(ScenarioError, match=r"site\(s\) \[0\] clicked 4\d\d µm"):
        pick(holed, np.ones(3), np.array([[90e-6 + 400e-6, 0.0, 0.0]]),
             np.random.default_rng(0), 0.0)


def test_the_targeting_streams_are_apart_from_every_other_kind():
    from scenarios.seeds import DOMAINS, streams
    from scenarios.targeting.runner import DOMAIN, STREAMS

    assert len(set(DOMAINS.values())) == len(DOMAINS) and DOMAIN == DOMAINS["targeting"]
    draws = {streams(7, STREAMS, domain=DOMAIN)["pick"].random()}
    for d in (None, *DOMAINS.values()):
        if d != DOMAIN:
            draws |= {g.random() for g in streams(7, ("a", "b", "c"), domain=d).values()}
    assert len(draws) == 1 + 3 * len(DOMAINS)


def test_sites_outside_the_oct_field_are_refused_before_anything_runs(monkeypatch):
    from scenarios.targeting import runner

    monkeypatch.setattr(runner, "run", lambda *a, **k: pytest.fail("the registration ran"))
    scn = parse(_data(sites=[{"name": "in", "x_mm": 1.0, "y_mm": 0.0},
                             {"name": "edge", "x_mm": 0.0, "y_mm": -5.5}]) | {"world": "ideal"})
    with pytest.raises(ScenarioError, match=r"\|y\| <= 5\.00 mm.*got edge outside"):
        runner.run_targeting(scn)


def test_the_budget_switches_each_source_off_and_only_that():
    scn = load(TARGETING_FILES / "porcine.toml")
    runs = budget.plan_budget([("porcine", scn)], [0, 1])
    rows = list(dict.fromkeys(r.labels["source_off"] for r in runs))
    assert rows == [budget.ALL, *budget.SOURCES, budget.NONE] and len(runs) == 14
    by = {r.labels["source_off"]: r.scenario for r in runs if r.labels["seed"] == 0}
    assert by[budget.ALL] == scn
    assert by["registration"].targeting.registration == "exact"
    assert by["registration"].model_copy(update={"targeting": scn.targeting}) == scn
    assert by["eye deformation"].eye.iop_change_mmhg == 0.0
    assert by["eye deformation"].eye.rigid_shell is True
    assert by["kinematics and calibration"].robot.error is False
    assert by[budget.NONE].world == "ideal"
    every = budget.switched_off(scn, budget.NONE)
    for source in budget.SOURCES:
        assert budget.switched_off(scn, source).items() <= every.items()


def test_the_budget_table_pairs_the_seeds():
    rows = [{"file": "f", "eye": "e", "seed": s, "status": "ok", "source_off": src,
             "targeting_error_um": v} for src, vals in ((budget.ALL, (100.0, 130.0)),
                                                        ("registration", (60.0, 80.0)))
            for s, v in enumerate(vals)]
    text = budget.budget_markdown(rows)
    line = next(t for t in text.splitlines() if t.startswith("| registration"))
    # adds: (40 + 50) / 2 = 45, 95 % CI t(1) 12.71 x 5 = 63.5; quadrature:
    # sqrt((100² + 130²) / 2 - (60² + 80²) / 2) = sqrt(8450) = 91.9
    assert "| +45.0 ± 63.5 | 91.9 |" in line and "| 70.0 ± 127.1 |" in line
    table = [t for t in text.splitlines() if t.startswith("|")]
    assert len({t.count("|") for t in table}) == 1            # one cell count: a table
    failed = rows + [rows[0] | {"seed": 2, "status": "failed: x", "targeting_error_um": 1e4}]
    line = next(t for t in budget.budget_markdown(failed).splitlines()
                if t.startswith("| all sources"))
    assert "| 115.0 ±" in line and "| 1 |" in line            # not ok: counted, not averaged
