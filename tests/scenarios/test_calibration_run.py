"""Calibration scenarios (seed 001) end to end: the shipped files at full resolution against
the issue's bar (mean L2 target error <= 25 µm, board and retina; dewarping removes error),
reduced runs for determinism, the CLI and the recording; the statistics in closed form."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scenarios.calibration.evaluation import detection_errors, error_table
from scenarios.calibration.runner import run_calibration
from scenarios.calibration.schema import CalibrationScenario
from scenarios.record import make_recorder
from scenarios.errors import ScenarioError
from scenarios.schema import load, parse
from scenarios.shipped import CALIBRATION_FILES, REGISTRATION_FILES

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]
VOXEL = np.array([3e-3 / 512, 3.6e-6, 3e-3 / 512])


def _reduced(scn, n_targets=3, sources=("manual",), grid=(256, 512, 256)):
    """Half the voxels per axis, fewer targets: the same procedure in a few seconds."""
    return scn.model_copy(update={
        "scanner": scn.scanner.model_copy(update={"grid": grid}),
        "target": scn.target.model_copy(update={"n_targets": n_targets}),
        "tips": scn.tips.model_copy(update={"sources": sources})})


@pytest.fixture(scope="module")
def board():
    return run_calibration(load(CALIBRATION_FILES / "board.toml")).figures


@pytest.fixture(scope="module")
def retina():
    return run_calibration(load(CALIBRATION_FILES / "subretinal.toml")).figures


def test_shipped_calibration_scenarios_validate():
    names = sorted(p.stem for p in CALIBRATION_FILES.glob("*.toml"))
    assert names == ["board", "subretinal"]
    for p in CALIBRATION_FILES.glob("*.toml"):
        scn = load(p)
        assert isinstance(scn, CalibrationScenario) and scn.kind == "calibration"
        assert scn.calibration.n_points == 9 and scn.scanner.grid == (512, 1024, 512)


def test_calibration_schema_lists_every_problem():
    with pytest.raises(ScenarioError) as exc:
        parse({"name": "x", "kind": "calibration", "target": {"name": "cornea"},
               "calibration": {"n_points": 3}, "tips": {"sources": ["manual", "manual"]},
               "scanner": {"fan_mm": 3}})
    text = str(exc.value)
    for where in ("target.name", "calibration.n_points", "tips", "scanner.fan_mm"):
        assert where in text, text
    with pytest.raises(ScenarioError, match="kind: expected one of"):
        parse({"name": "x", "kind": "surgery"})


def test_board_meets_the_target_error(board):
    """Seed 001: 24.7 µm manual, 29.1 µm automatic; the issue asks <= 25 µm."""
    assert board["n_calibration_points"] == 9 and board["tables"]["manual"]["n"] == 10
    for key in ("mean_l2_um_manual", "mean_l2_um_automatic", "mean_l2_um_true"):
        assert 0 < board[key] <= 25.0, (key, board[key])
    assert board["detection"]["n_missing"] == 0
    assert board["detection"]["max_l2_um"] < 4 * np.linalg.norm(VOXEL) * 1e6   # ~2 voxels
    assert board["servo_error_um_max"] < 2.5                     # 1 µm loop + settling
    for source in ("manual", "automatic"):
        residuals = np.asarray(board["calibration"][source]["residuals_um"])
        assert residuals.shape == (9, 3)
        assert board["calibration"][source]["rmse_um"] < 15.0
    t = board["tables"]["manual"]
    np.testing.assert_allclose(np.square(t["rmse_um"]),
                               np.square(t["mean_um"]) + np.square(t["std_um"]), rtol=1e-9)
    assert board["rmse_um_manual"] == t["rmse_um"][3]


def test_retina_meets_the_target_error_and_dewarping_matters(retina):
    """Seed 001: 23.3 µm manual, 23.8 µm automatic; dewarping removes what refraction adds."""
    assert retina["tables"]["manual"]["n"] == 4
    for key in ("mean_l2_um_manual", "mean_l2_um_automatic", "mean_l2_um_true"):
        assert 0 < retina[key] <= 25.0, (key, retina[key])
    dw = retina["dewarping"]
    # without dewarping the tip lands too deep by about (1 - 1 / 1.33) of the image depth
    assert dw["removed_um"] > 40.0 and dw["true_mean_l2_um_off"] > 3 * dw["true_mean_l2_um_on"]
    v_error_off = retina["tables"]["manual_no_dewarp"]["mean_um"][1]
    assert v_error_off > 0.8 * retina["tables"]["manual_no_dewarp"]["mean_um"][3]


def test_same_seed_same_figures_and_another_seed_differs():
    scn = _reduced(load(CALIBRATION_FILES / "board.toml"))
    a, b = (run_calibration(scn).figures for _ in range(2))
    assert a["tables"] == b["tables"] and a["true"] == b["true"]
    other = run_calibration(scn.model_copy(update={"seed": 1})).figures
    assert other["tables"]["manual"]["l2_um"] != a["tables"]["manual"]["l2_um"]


def test_calibration_recording_verifies(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    subprocess.run([rerun, "analytics", "disable"], capture_output=True)
    scn = _reduced(load(CALIBRATION_FILES / "subretinal.toml"), n_targets=2)
    rec = make_recorder("save", "calibration", tmp_path / "recording.rrd")
    run_calibration(scn, rec)
    rec.close()
    out = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "recording.rrd")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def test_cli_runs_a_calibration_and_rejects_bad_input(tmp_path):
    scn = tmp_path / "small.toml"
    scn.write_text('name = "small"\nkind = "calibration"\n[target]\nname = "board"\n'
                   'n_targets = 2\n[scanner]\ngrid = [256, 512, 256]\n'
                   '[tips]\nsources = ["manual"]\n')
    out = subprocess.run(EYESIM + ["calibrate", str(scn), "--out", str(tmp_path / "r")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads((tmp_path / "r" / "result.json").read_text())
    for key in ("mean_l2_um_manual", "mean_l2_um_true", "rmse_um_manual",
                "n_calibration_points", "calibration", "versions"):
        assert key in data
    assert {"report.md", "errors.png"} <= {p.name for p in (tmp_path / "r").iterdir()}
    registration = REGISTRATION_FILES / "model_eye_T2_S3.toml"
    too_many = tmp_path / "many.toml"
    too_many.write_text(scn.read_text().replace("n_targets = 2", "n_targets = 40"))
    # refused before running: nothing written; failed while running: a failure record only
    for args, words, record in ((["calibrate", str(registration)], "kind 'calibration'", False),
                                (["run", str(too_many)], "board holes", True)):
        folder = tmp_path / f"bad_{record}"
        bad = subprocess.run(EYESIM + args + ["--out", str(folder)], capture_output=True,
                             text=True)
        assert bad.returncode == 2 and words in bad.stderr, bad.stderr[-2000:]
        assert "Traceback" not in bad.stderr
        written = sorted(p.name for p in folder.iterdir()) if folder.exists() else []
        assert written == (["result.json"] if record else [])
        if record:
            failure = json.loads((folder / "result.json").read_text())
            assert failure["status"] == "failed" and "board holes" in failure["error"]
            assert failure["seed"] == failure["scenario"]["seed"]


def test_error_table_closed_form():
    e = np.array([[3.0, -4.0, 0.0], [0.0, 0.0, 12.0], [np.nan, np.nan, np.nan]]) * 1e-6
    t = error_table(e, VOXEL)
    assert (t["n"], t["n_missing"]) == (2, 1)
    np.testing.assert_allclose(t["mean_um"], [1.5, 2.0, 6.0, 8.5])
    np.testing.assert_allclose(t["rmse_um"], [np.sqrt(4.5), np.sqrt(8.0), np.sqrt(72.0),
                                              np.sqrt((25 + 144) / 2)])
    np.testing.assert_allclose(t["std_um"], [1.5, 2.0, 6.0, 3.5])
    np.testing.assert_allclose(t["mean_vox"][:3], np.array(t["mean_um"][:3]) * 1e-6 / VOXEL)
    assert t["l2_um"][:2] == pytest.approx([5.0, 12.0]) and np.isnan(t["l2_um"][2])
    empty = error_table(np.full((2, 3), np.nan), VOXEL)
    assert empty["n"] == 0 and np.isnan(empty["mean_um"][3])


def test_detection_errors_split_bias_from_spread():
    shown = np.zeros((4, 3))
    found = np.array([[1.0, 10.0, 0.0], [-1.0, 10.0, 0.0], [1.0, 12.0, 0.0],
                      [-1.0, 8.0, 0.0]]) * 1e-6
    d = detection_errors(found, shown)
    np.testing.assert_allclose(d["bias_um"], [0.0, 10.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(d["std_um"], [1.0, np.sqrt(2.0), 0.0], atol=1e-12)
    np.testing.assert_allclose(d["mean_abs_um"], [1.0, 10.0, 0.0])
