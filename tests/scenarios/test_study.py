"""Studies (``eyesim study --scenario ... --vary``): assignments, validation before running,
one row per value and seed, the report."""

import subprocess
import sys

import pytest

from scenarios.overrides import with_value
from scenarios.schema import load
from scenarios.shipped import CALIBRATION_FILES
from scenarios.study import plan_study, run_study, summarise, write_study_report

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

BOARD = CALIBRATION_FILES / "board.toml"
EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]


def test_a_small_study_writes_rows_and_a_report(tmp_path):
    scn = load(BOARD)
    for key, value in (("tips.sources", ["manual"]), ("scanner.grid", [256, 512, 256]),
                       ("target.n_targets", 2)):
        scn = with_value(scn, key, value)
    rows = run_study(plan_study(scn, "tips.manual_noise_um", [0.0, 30.0], 1),
                     "tips.manual_noise_um", tmp_path)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    assert (tmp_path / "study.csv").read_text().count("\n") == 3
    assert all((tmp_path / r["run"] / "result.json").exists() for r in rows)
    summary = summarise(rows)
    assert [s["value"] for s in summary] == [0.0, 30.0]
    assert "mean_l2_um_automatic" not in summary[0]           # no automatic pass was run
    report = write_study_report(tmp_path, rows, "tips.manual_noise_um")
    assert "| 30.0 | 1/1 |" in report.read_text() and (tmp_path / "study.png").exists()


def test_cli_study_needs_scenario_and_vary_and_rejects_bad_keys(tmp_path):
    for args in (["--vary", "calibration.n_points=4,9"],
                 ["--scenario", str(BOARD), "--vary", "calibration.n_pts=4,9"],
                 ["--scenario", str(BOARD), "--vary", "calibration.n_points=4",
                  "--repeats", "0"],
                 ["--scenario", str(BOARD), "--vary", "calibration.n_points=4,9",
                  "--vary", "tips.manual_noise_um=0,8"]):
        out = subprocess.run(EYESIM + ["study", *args, "--out", str(tmp_path / "s")],
                             capture_output=True, text=True)
        assert out.returncode == 2, out.stderr[-2000:]
        assert "Traceback" not in out.stderr and not (tmp_path / "s").exists()


def test_a_failed_run_is_a_row_and_a_result_not_the_end(tmp_path):
    """No needle brighter than 255: no tips, no map; the run fails, the study goes on."""
    scn = load(BOARD)
    for key, value in (("tips.sources", ["automatic"]), ("scanner.grid", [128, 256, 128]),
                       ("target.n_targets", 1), ("tips.threshold", 255)):
        scn = with_value(scn, key, value)
    rows = run_study(plan_study(scn, "calibration.n_points", [4], 1), "calibration.n_points",
                     tmp_path)
    assert rows[0]["status"].startswith("failed: calibration (automatic tips)")
    result = (tmp_path / rows[0]["run"] / "result.json").read_text()
    assert '"status": "failed"' in result
