import json
import subprocess
import sys
from pathlib import Path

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
