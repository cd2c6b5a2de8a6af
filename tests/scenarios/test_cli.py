import json
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.shipped import REGISTRATION_FILES

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]


def _run(*args):
    return subprocess.run(EYESIM + list(args), capture_output=True, text=True)


def test_demo_writes_result_and_table(tmp_path: Path):
    out = _run("demo", "--out", str(tmp_path), "--eye", "model_eye", "--seed", "3")
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads((tmp_path / "result.json").read_text())
    row = data["eyes"][0]
    assert row["eye"] == "model_eye" and data["seed"] == 3
    assert abs(row["radius_oct_after_cc_mm"] - row["radius_iioct_mm"]) < 0.05
    assert row["cd_um_with_cc"] < row["cd_um_without_cc"]
    assert {"numpy", "open3d", "eyesim"} <= set(data["versions"])
    assert "R OCT after CC" in out.stdout


def test_bad_option_exits_2_and_writes_nothing(tmp_path: Path):
    out = _run("demo", "--out", str(tmp_path / "x"), "--eye", "human")
    assert out.returncode == 2
    assert "model_eye" in out.stderr and "Traceback" not in out.stderr
    assert not (tmp_path / "x").exists()


def test_unknown_command_exits_2():
    assert _run("frobnicate").returncode == 2


SCENARIO = REGISTRATION_FILES / "model_eye_T2_S3.toml"


def test_validate_reports_every_problem(tmp_path: Path):
    assert _run("validate", str(SCENARIO)).returncode == 0
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\n[eye]\npreset = "human"\n[robot]\nname = "sher"\nspeed = 3\n')
    out = _run("validate", str(bad))
    assert out.returncode == 2
    assert "eye.preset" in out.stderr and "robot.speed" in out.stderr and "trajectory" in out.stderr


def test_run_writes_result(tmp_path: Path):
    # the path acquired as designed and judged on its own cloud: no dense T1 scan (the sweep's
    # tests run that one)
    out = _run("run", str(SCENARIO), "--out", str(tmp_path / "r"), "--set",
               'trajectory.source="acquired"', "--set", 'evaluation.reference="trajectory"')
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads((tmp_path / "r" / "result.json").read_text())
    assert data["scenario"]["name"] == "model_eye T2 S3" and data["cd_um"] > 0
    picture = (tmp_path / "r" / "registration.png").read_bytes()
    assert picture[:8] == b"\x89PNG\r\n\x1a\n" and len(picture) > 50_000


def test_bad_input_exits_2_without_partial_results(tmp_path: Path):
    for args in (("run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "a")),
                 ("run", str(SCENARIO), "--rerun", "maybe", "--out", str(tmp_path / "b")),
                 ("sweep", "--eye", "human", "--out", str(tmp_path / "c")),
                 ("sweep", "--spacing", "S4", "--out", str(tmp_path / "d")),
                 ("report", str(tmp_path))):
        out = _run(*args)
        assert out.returncode == 2, (args, out.stderr[-500:])
        assert "Traceback" not in out.stderr
    assert not any((tmp_path / n).exists() for n in "abcd")
