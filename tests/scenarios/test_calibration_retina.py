"""The retina calibration scenario (seed 001) end to end: the shipped file at full resolution
against the issue's bar (mean L2 target error <= 25 µm; dewarping removes error), and the
recording of a reduced run."""

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import rerun.chunk as rrc
from scenario_helpers import reduced_calibration

from scenarios.calibration.runner import run_calibration
from scenarios.record import make_recorder
from scenarios.schema import load
from scenarios.shipped import CALIBRATION_FILES

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator


@pytest.fixture(scope="module")
def retina():
    return run_calibration(load(CALIBRATION_FILES / "subretinal.toml")).figures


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


def test_calibration_recording_verifies(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    subprocess.run([rerun, "analytics", "disable"], capture_output=True)
    scn = reduced_calibration(load(CALIBRATION_FILES / "subretinal.toml"), n_targets=2)
    rec = make_recorder("save", "calibration", tmp_path / "recording.rrd")
    result = run_calibration(scn, rec)
    rec.close()
    out = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "recording.rrd")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    rows = {}
    for chunk in rrc.RrdReader(tmp_path / "recording.rrd").stream():
        if "calibration" in chunk.timeline_names:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    # every calibration volume on the calibration timeline, with its true and found tips
    n = result.figures["n_calibration_points"]
    assert rows["/oct/calibration_volume"] == n and rows["/oct/calibration_volume/true"] == n
    assert rows["/oct/calibration_volume/manual"] > 0
