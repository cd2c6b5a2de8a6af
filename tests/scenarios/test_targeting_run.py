"""Targeting end to end: the shipped files through ``eyesim run`` on both eyes, the tip's
error against the registration's own error at the site, and the error budget's runs."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios.overrides import with_values
from scenarios.registration.acquire import Acquirer
from scenarios.schema import load
from scenarios.shipped import TARGETING_FILES
from scenarios.targeting import budget
from scenarios.targeting.runner import run_targeting

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]
ONE_SITE = [{"name": "a", "x_mm": 1.0, "y_mm": 0.6}, {"name": "b", "x_mm": -1.2, "y_mm": 0.0}]


@pytest.mark.parametrize("stem", ["model_eye", "porcine"])
def test_the_shipped_targeting_files_run_from_the_cli(tmp_path: Path, stem):
    rerun = ["--rerun", "save"] if stem == "porcine" else []
    out = subprocess.run(EYESIM + ["run", str(TARGETING_FILES / f"{stem}.toml"), "--out",
                                   str(tmp_path), *rerun], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    f = json.loads((tmp_path / "result.json").read_text())
    assert f["scenario"]["kind"] == "targeting" and len(f["sites"]) == 6
    errors = [r["error_um"] for r in f["sites"]]
    assert f["targeting_error_um"] == pytest.approx(np.mean(errors))
    assert f["min_margin_um"] == min(r["min_margin_um"] for r in f["sites"])
    # a 1 mm standoff and errors of a registration's size: reached, nothing touched
    assert 5.0 < f["targeting_error_um"] < 500.0 and f["n_touched"] == 0
    assert 500.0 < f["min_margin_um"] < 1100.0
    report = (tmp_path / "report.md").read_text()
    assert "| ring030 |" in report and "Targeting error" in report
    assert (tmp_path / "targets.png").read_bytes()[:4] == b"\x89PNG"
    assert "targeting error" in out.stdout
    if rerun:
        _check_recording(tmp_path / "recording.rrd", [r["name"] for r in f["sites"]])


def _check_recording(path: Path, names: list[str]) -> None:
    """The recording verifies and holds each site's approach and the stopped tips."""
    import rerun.chunk as rrc

    exe = shutil.which("rerun", path=str(Path(sys.executable).parent))
    verify = subprocess.run([exe, "rrd", "verify", str(path)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr[-2000:]
    entities = {chunk.entity_path for chunk in rrc.RrdReader(path).stream()}
    assert {f"/world/targeting/{n}/approach" for n in names} <= entities
    assert {"/world/targeting/stopped", "/world/targeting/intended", "/clouds/iioct"} <= entities


def _small(world: str, stem: str = "model_eye", **targeting):
    scn = load(TARGETING_FILES / f"{stem}.toml")
    return with_values(scn, {"world": world, "targeting.sites": ONE_SITE,
                             **{f"targeting.{k}": v for k, v in targeting.items()}})


@pytest.fixture(scope="module")
def ideal_acquirer():
    """One Acquirer for the ideal-world runs below (their acquisitions are the same)."""
    return Acquirer()


def test_an_exact_robot_stops_where_the_registration_sent_it(ideal_acquirer):
    """Ideal world (exact SHER): the tip's error is the registration's error at the site,
    measured independently (the mapped pick against the site's true place)."""
    out = run_targeting(_small("ideal"), ideal_acquirer)
    for r in out.figures["sites"]:
        assert r["servo_residual_um"] < 1.0
        assert r["error_um"] == pytest.approx(r["mapping_error_um"], abs=3.0)
        assert r["error_um"] > 5.0                      # a registration is never exact


def test_an_exact_map_leaves_the_pick_and_the_same_seed_gives_the_same_run(ideal_acquirer):
    """With the truth's map, zero pick noise and an exact robot the error is the pick's:
    the snapped A-scan's true place against the site; a fresh Acquirer gives the same run."""
    scn = _small("ideal", registration="exact", pick_noise_um=0.0)
    a, b = run_targeting(scn, ideal_acquirer), run_targeting(scn, Acquirer())
    for r in a.figures["sites"]:
        assert r["error_um"] == pytest.approx(r["pick_error_um"], abs=3.0)
        assert r["pick_error_um"] < 60.0                # half a B-scan spacing and a pixel
    same = [{k: v for k, v in o.figures.items() if k != "timings_s"} for o in (a, b)]
    assert json.dumps(same[0]) == json.dumps(same[1])


def test_budget_rows_run_and_make_a_table(tmp_path: Path):
    """The porcine eye (robot error, a mobile eye, deformation): the exact map sends each pick
    to where its voxel truly is, in the robot's measured frame at the scan's mean eye pose, so
    its error from the site's true place there is the pick's own."""
    scn = _small("realistic", "porcine")
    runs = [r for r in budget.plan_budget([("porcine", scn)], [0])
            if r.labels["source_off"] in (budget.ALL, "registration")]
    rows = budget.run_budget(runs, tmp_path)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    by = {r["source_off"]: r for r in rows}
    assert by["registration"]["targeting_error_um"] < by[budget.ALL]["targeting_error_um"]
    assert by["registration"]["tre_um"] == by[budget.ALL]["tre_um"]       # same registration
    exact = json.loads((tmp_path / rows[1]["run"] / "result.json").read_text())["sites"]
    for r in exact:
        assert r["mapping_error_um"] == pytest.approx(r["pick_error_um"], abs=2.0)
    budget.write_budget_report(tmp_path, rows)
    assert "| registration |" in (tmp_path / "budget.md").read_text()
    assert (tmp_path / "budget.png").exists() and (tmp_path / "budget.csv").exists()


def test_budget_refuses_a_registration_file(tmp_path: Path):
    from scenarios.shipped import REGISTRATION_FILES

    out = subprocess.run(EYESIM + ["budget", str(REGISTRATION_FILES / "model_eye_T1_S1.toml"),
                                   "--out", str(tmp_path / "b")], capture_output=True, text=True)
    assert out.returncode == 2 and "expected a targeting scenario" in out.stderr
    assert not (tmp_path / "b").exists()
