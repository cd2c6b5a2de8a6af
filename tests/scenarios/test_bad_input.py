"""Bad input, failed runs and records: a clear error with exit 2 or an honest record, never a
traceback, a false "ok" or lost data. None of these runs the simulator: scenarios are refused
before it starts, and the batch engine is driven by a fake executor."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios.batch import Outcome, Planned, run_one, run_plan
from scenarios.errors import ConfigurationError, ScenarioError
from scenarios.io import write_json
from scenarios.overrides import with_value
from scenarios.record import make_recorder
from scenarios.schema import load, parse
from scenarios.shipped import CALIBRATION_FILES, REGISTRATION_FILES
from scenarios.study import plan_study, summarise, write_study_report
from sim.errors import SimError

EYESIM = [sys.executable, "-c", "from scenarios.cli import main; main()"]
T2S3 = REGISTRATION_FILES / "model_eye_T2_S3.toml"


def eyesim(*args, env=None):
    out = subprocess.run(EYESIM + [str(a) for a in args], capture_output=True, text=True,
                         env=env)
    assert "Traceback" not in out.stderr, out.stderr[-3000:]
    return out


# --- files that are not scenarios, strict values (items 3, 9) -------------------------------

def test_validate_reports_every_bad_file_in_one_pass(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x00\x01\xff")
    kind = tmp_path / "kind.toml"
    kind.write_text('name = "x"\nkind = [1]\n')
    out = eyesim("validate", tmp_path, binary, kind, T2S3)
    assert out.returncode == 2
    assert "got a directory" in out.stderr and "binary data" in out.stderr
    assert "kind: expected one of" in out.stderr and f"ok {T2S3}" in out.stdout


@pytest.mark.parametrize("edit, where", [
    (("seed = 0", "seed = -1"), "seed"),
    (("seed = 0", "seed = true"), "seed"),
    (("seed = 0", 'seed = "3"'), "seed"),
    (("closed_sky = false", 'closed_sky = "yes"'), "eye.closed_sky"),
    (("rate_hz = 40.0", 'rate_hz = "40"'), "trajectory.rate_hz"),
    (("rate_hz = 40.0", "rate_hz = inf"), "trajectory.rate_hz"),
    (("[pipeline]", "[oct]\ngrid = [0, -3]\n\n[pipeline]"), "oct.grid"),
])
def test_no_quiet_coercion_and_bounded_values(edit, where):
    text = T2S3.read_text()
    assert edit[0] in text
    with pytest.raises(ScenarioError, match=where.replace(".", r"\.")):
        parse(__import__("tomllib").loads(text.replace(*edit)))


def test_negative_seed_is_refused_from_the_cli_before_running(tmp_path):
    out = eyesim("run", T2S3, "--seed", "-1", "--out", tmp_path / "r")
    assert out.returncode == 2 and "seed" in out.stderr and not (tmp_path / "r").exists()


def test_an_empty_spacing_list_is_refused(tmp_path):
    out = eyesim("sweep", "--spacing", "", "--out", tmp_path / "s")
    assert out.returncode == 2 and not (tmp_path / "s").exists()


def test_an_unwritable_out_is_refused_before_any_simulation(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    out = eyesim("run", T2S3, "--out", blocker / "r")
    assert out.returncode == 2 and "writable" in out.stderr


def test_spawn_without_a_viewer_is_a_clear_error(tmp_path):
    env = dict(os.environ, PATH="/nonexistent")
    out = eyesim("run", T2S3, "--rerun", "spawn", "--out", tmp_path / "r", env=env)
    assert out.returncode == 2 and "--rerun spawn" in out.stderr, out.stderr[-2000:]


def test_help_text_keeps_its_brackets():
    assert "[x,y,z]" in eyesim("fig8", "--help").stdout
    assert "[default: T1,T2]" in " ".join(eyesim("sweep", "--help").stdout.split())


# --- the batch engine (items 2, 4, 6, 10, 12) -----------------------------------------------

def _plan(*names):
    scn = load(T2S3)
    return [Planned(n, scn, {"run": n}) for n in names]


def _execute(fail: dict):
    """A fake executor: figures {"x": 1.0}, status from ``fail`` (an exception to raise or a
    status string) per scenario name of the folder."""
    def execute(scn, folder: Path, recorder) -> Outcome:
        what = fail.get(folder.name, "ok")
        if isinstance(what, Exception):
            raise what
        recorder.scalar("/x", 1.0)
        return Outcome({"x": 1.0, "inf": float("inf")}, what)
    return execute


def test_any_run_error_is_a_failed_row_and_the_batch_goes_on(tmp_path):
    fail = {"a": SimError("tip 200 µm inside the retina"), "b": ScenarioError("bad"),
            "c": "ICP stopped early, pose kept: few correspondences"}
    rows = run_plan(_plan("a", "b", "c", "d"), tmp_path, _execute(fail), "t.csv")
    assert [r["status"][:6] for r in rows] == ["failed", "failed", "ICP st", "ok"]
    record = json.loads((tmp_path / "a" / "result.json").read_text())
    assert record["status"] == "failed" and "inside the retina" in record["error"]
    assert record["seed"] == 0
    # the table and result.json agree on a run that stopped early (item 2)
    assert json.loads((tmp_path / "c" / "result.json").read_text())["status"].startswith("ICP")


def test_result_json_is_strict(tmp_path):
    run_plan(_plan("a"), tmp_path, _execute({}), "t.csv")
    text = (tmp_path / "a" / "result.json").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard JSON constant {c}"))
    write_json(tmp_path / "nan.json", {"v": [float("nan"), 1.0]})
    assert json.loads((tmp_path / "nan.json").read_text()) == {"v": [None, 1.0]}


def test_a_used_folder_keeps_its_rows_and_refuses_to_overwrite(tmp_path):
    run_plan(_plan("a", "b"), tmp_path, _execute({}), "t.csv")
    rows = run_plan(_plan("c"), tmp_path, _execute({}), "t.csv")
    assert [r["run"] for r in rows] == ["c", "a", "b"]
    assert (tmp_path / "t.csv").read_text().count("\n") == 4
    with pytest.raises(ConfigurationError, match="--overwrite"):
        run_plan(_plan("a"), tmp_path, _execute({}), "t.csv")
    assert len(run_plan(_plan("a"), tmp_path, _execute({}), "t.csv", overwrite=True)) == 3


def test_recordings_stay_in_step_with_results(tmp_path):
    folder = tmp_path / "r"
    (planned,) = _plan("r")
    run_one(planned, folder, _execute({}), rerun="save")
    recording = (folder / "recording.rrd").read_bytes()
    # a failed --rerun save run keeps the earlier recording
    run_one(planned, folder, _execute({"r": SimError("x")}), rerun="save")
    assert (folder / "recording.rrd").read_bytes() == recording
    assert "recording.rrd" in json.loads((folder / "result.json").read_text())[
        "files_from_earlier_run"]
    # a finished run without a recording leaves no stale one beside its result
    run_one(planned, folder, _execute({}), rerun="off")
    assert not (folder / "recording.rrd").exists()
    assert not list(folder.glob(".*partial"))


# --- studies (items 5, 6) ---------------------------------------------------------------------

def test_varying_the_seed_uses_the_values_and_refuses_negative_ones():
    scn = load(CALIBRATION_FILES / "board.toml")
    runs = plan_study(scn, "seed", [3, 5], repeats=2)
    assert [r.scenario.seed for r in runs] == [3, 4, 5, 6]
    with pytest.raises(ScenarioError, match="seed"):
        plan_study(scn, "seed", [-1, 0], repeats=1)


def test_a_study_with_a_failed_value_still_reports(tmp_path):
    rows = [{"run": "a", "key": "k", "value": 1, "seed": 0, "status": "failed: x"},
            {"run": "b", "key": "k", "value": 2, "seed": 0, "status": "ok", "mfme_um": 5.0}]
    assert [s["runs"] for s in summarise(rows)] == ["0/1", "1/1"]
    text = write_study_report(tmp_path, rows, "k").read_text()
    assert "| 1 | 0/1 |" in text and "| 2 | 1/1 |" in text


def test_a_recorder_in_an_unknown_mode_is_refused(tmp_path):
    with pytest.raises(ConfigurationError):
        make_recorder("stream", "x", tmp_path / "r.rrd")
    assert with_value(load(T2S3), "seed", 7).seed == 7
