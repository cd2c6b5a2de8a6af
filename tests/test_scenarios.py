"""Headless scenario tests: every shipped scenario validates and runs (OCT at reduced
resolution), CC lowers the Chamfer distance in every configuration, same seed -> same figures."""

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios.acquire import Acquirer
from scenarios.record import make_recorder
from scenarios.report import write_report
from scenarios.runner import pipeline_config, run
from scenarios.schema import ScenarioError, load, parse
from scenarios.sweep import SCENARIO_DIR, SweepFilter, plan_runs, sweep

FILES = sorted(SCENARIO_DIR.glob("*.toml"))
REDUCED_GRID = (256, 64)
RESULT_KEYS = {"radius_iioct_mm", "radius_oct_before_cc_mm", "radius_oct_after_cc_mm", "mfme_um",
               "tre_um", "cd_um", "n_iioct_points", "acquisition_time_s", "timings_s",
               "versions", "scenario"}


def _reduced(scn):
    return scn.model_copy(update={"oct": scn.oct.model_copy(update={"grid": REDUCED_GRID})})


def test_twelve_scenarios_ship_and_validate():
    assert len(FILES) == 12
    for f in FILES:
        scn = load(f)
        assert scn.robot.name == ("sher" if scn.eye.preset == "model_eye" else "rcm4dof")
        assert scn.eye.closed_sky == (scn.eye.preset == "porcine")


def test_schema_lists_every_problem():
    with pytest.raises(ScenarioError) as info:
        parse({"name": "x", "eye": {"preset": "human", "closed_skyy": True},
               "robot": {"name": "sher", "mode": "fast"},
               "trajectory": {"name": "T1", "spacing": "S9"}})
    text = str(info.value)
    assert "4 problem(s)" in text and "model_eye" in text and "unknown key" in text
    assert "'S1', 'S2' or 'S3'" in text and "kinematic" in text


def test_units_are_converted_once():
    cfg = pipeline_config(load(FILES[0]))
    assert cfg.icp.max_distance == pytest.approx(20e-6)
    assert cfg.icp.coarse_distance == pytest.approx(80e-6)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    runs = [(name, _reduced(scn)) for name, scn in plan_runs(SweepFilter())]
    rows = sweep(runs, out)
    return out, rows


def test_every_scenario_runs(swept):
    out, rows = swept
    assert len(rows) == 24
    for r in rows:
        assert r["status"] == "ok" or r["status"].startswith("ICP stopped early"), r
        data = json.loads((out / r["run"] / "result.json").read_text())
        assert RESULT_KEYS <= set(data)
        assert all(math.isfinite(data[k]) for k in ("cd_um", "mfme_um", "tre_um"))


def test_cc_lowers_the_chamfer_distance_everywhere(swept):
    _, rows = swept
    by = {(r["eye"], r["trajectory"], r["spacing"], r["cc"]): r for r in rows}
    for (eye, t, s, cc), r in by.items():
        if cc:
            assert r["cd_um"] < by[(eye, t, s, False)]["cd_um"], (eye, t, s)


def test_cc_restores_the_iioct_radius(swept):
    _, rows = swept
    for r in rows:
        if r["cc"] and r["eye"] == "model_eye":
            assert abs(r["radius_oct_after_cc_mm"] - r["radius_iioct_mm"]) < 0.05


def test_report_is_written(swept):
    out, _ = swept
    report = write_report(out).read_text()
    assert "Table 1" in report and "paired t-test" in report
    assert (out / "table1.csv").exists() and list(out.glob("fig7_*.png"))


def test_same_seed_same_figures():
    scn = _reduced(load(SCENARIO_DIR / "porcine_T2_S3.toml"))
    a, b = run(scn, Acquirer()).figures, run(scn, Acquirer()).figures
    for k in ("cd_um", "mfme_um", "tre_um", "radius_oct_after_cc_mm", "radius_iioct_mm"):
        assert a[k] == pytest.approx(b[k], rel=1e-9)
    other = run(scn.model_copy(update={"seed": 1}), Acquirer()).figures
    assert other["cd_um"] != a["cd_um"]


def test_rerun_recording_verifies(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert rerun, "the rerun CLI ships with rerun-sdk"
    subprocess.run([rerun, "analytics", "disable"], capture_output=True)
    scn = _reduced(load(SCENARIO_DIR / "model_eye_T2_S3.toml"))
    rec = make_recorder("save", "test", tmp_path / "recording.rrd")
    run(scn, Acquirer(), rec)
    rec.close()
    out = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "recording.rrd")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_a_failed_run_leaves_no_recording(tmp_path):
    rec = make_recorder("save", "failed", tmp_path / "recording.rrd")
    rec.points("/clouds/iioct", np.zeros((3, 3)))
    rec.discard()
    assert not (tmp_path / "recording.rrd").exists()


def test_sweep_recordings_verify(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    runs = [(n, s.model_copy(update={"oct": s.oct.model_copy(update={"grid": (128, 32)})}))
            for n, s in plan_runs(SweepFilter(trajectories=("T2",), spacings=("S3",),
                                              eyes=("model_eye",), cc=(True,)))]
    sweep(runs, tmp_path, rerun="save")
    files = [tmp_path / "sweep.rrd", tmp_path / runs[0][0] / "recording.rrd"]
    out = subprocess.run([rerun, "rrd", "verify", *map(str, files)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr[-2000:]
