"""The board calibration scenario (seed 001) end to end: the shipped file at full resolution
against the issue's bar (mean L2 target error <= 25 µm), reduced runs for determinism, and the
CLI."""

import json
import subprocess
import sys

import numpy as np
import pytest
from scenario_helpers import reduced_calibration

from scenarios.calibration.runner import run_calibration
from scenarios.schema import load
from scenarios.shipped import CALIBRATION_FILES, REGISTRATION_FILES

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]
VOXEL = np.array([3e-3 / 512, 3.6e-6, 3e-3 / 512])


@pytest.fixture(scope="module")
def board():
    return run_calibration(load(CALIBRATION_FILES / "board.toml")).figures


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


def test_same_seed_same_figures_and_another_seed_differs():
    scn = reduced_calibration(load(CALIBRATION_FILES / "board.toml"), n_targets=2)
    a, b = (run_calibration(scn).figures for _ in range(2))
    assert a["tables"] == b["tables"] and a["true"] == b["true"]
    other = run_calibration(scn.model_copy(update={"seed": 1})).figures
    assert other["tables"]["manual"]["l2_um"] != a["tables"]["manual"]["l2_um"]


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
