"""Headless scenario tests: every shipped scenario validates and runs (OCT at reduced
resolution), CC lowers the Chamfer distance in every configuration, same seed -> same figures."""

import csv
import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from scenarios.errors import ScenarioError
from scenarios.overrides import with_value
from scenarios.record import make_recorder
from scenarios.registration.acquire import Acquirer
from scenarios.registration.report import cd_reduction, reference_table1, write_report
from scenarios.registration.runner import run
from scenarios.registration.specs import resolve
from scenarios.registration.sweep import SweepFilter, plan_runs, sweep
from scenarios.schema import load, parse
from scenarios.shipped import REGISTRATION_FILES

pytestmark = pytest.mark.slow      # end-to-end runs of the simulator

FILES = sorted(REGISTRATION_FILES.glob("*.toml"))
REDUCED_GRID = (256, 64)
RESULT_KEYS = {"radius_iioct_mm", "radius_oct_before_cc_mm", "radius_oct_after_cc_mm", "mfme_um",
               "tre_um", "cd_um", "n_iioct_points", "acquisition_time_s", "timings_s",
               "versions", "scenario", "cd_um_trajectory", "crop_radius_mm",
               "evaluation_reference", "n_reference_points"}


def _reduced(scn):
    return scn.model_copy(update={"oct": scn.oct.model_copy(update={"grid": REDUCED_GRID})})


def _own_reference(scn):
    """Judged against its own cloud: no dense reference scan (tests of what is recorded)."""
    return with_value(scn, "evaluation.reference", "trajectory")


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
    cfg = resolve(load(FILES[0])).pipeline
    assert cfg.icp.max_distance == pytest.approx(20e-6)
    assert cfg.icp.coarse_distance == pytest.approx(80e-6)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    runs = [replace(r, scenario=_reduced(r.scenario)) for r in plan_runs(SweepFilter())]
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


def _by_config(rows):
    return {(r["eye"], r["trajectory"], r["spacing"], r["cc"]): r for r in rows}


def test_cc_lowers_the_chamfer_distance_everywhere(swept):
    by = _by_config(swept[1])
    for (eye, t, s, cc), r in by.items():
        if cc:
            off = by[(eye, t, s, False)]
            assert r["cd_um"] < off["cd_um"], (eye, t, s)
            assert r["cd_um_trajectory"] < off["cd_um_trajectory"], (eye, t, s)


def test_cc_lowers_the_model_eye_chamfer_distance_by_70_percent(swept):
    """Issue bar (seed 000: 73-95 %), against the dense-grid reference."""
    by = _by_config(swept[1])
    for t in ("T1", "T2"):
        for s in ("S1", "S2", "S3"):
            on, off = by[("model_eye", t, s, True)], by[("model_eye", t, s, False)]
            assert on["cd_um"] <= 0.3 * off["cd_um"], (t, s, on["cd_um"], off["cd_um"])


def test_every_run_is_evaluated_against_the_dense_grid(swept):
    """The dense T1 S1 scan is the reference of all runs; for T1 S1 it is the run's own."""
    for r in swept[1]:
        assert r["evaluation_reference"] == "dense_grid"
        own = (r["trajectory"], r["spacing"]) == ("T1", "S1")
        assert (r["cd_um"] == r["cd_um_trajectory"]) == own, r["run"]
        if r["cc"]:           # the registered OCT covers the 10 x 10 mm grid: up to 5 mm
            assert r["crop_radius_mm"] > 3.5, r["run"]


def test_cc_restores_the_iioct_radius(swept):
    _, rows = swept
    for r in rows:
        if r["cc"] and r["eye"] == "model_eye":
            assert abs(r["radius_oct_after_cc_mm"] - r["radius_iioct_mm"]) < 0.05


def test_report_is_written(swept):
    out, _ = swept
    report = write_report(out).read_text()
    assert "Table 1" in report and "paired t-test" in report and "CD reduction %" in report
    assert "dense 10 × 10 mm S1 grid" in report
    assert (out / "table1.csv").exists() and list(out.glob("fig7_*.png"))
    first = next(csv.DictReader((out / "table1.csv").read_text().splitlines()))
    off, on = float(first["cd_um_without_cc"]), float(first["cd_um_with_cc"])
    assert float(first["cd_reduction_pct"]) == pytest.approx(100 * (1 - on / off))


def test_cd_reduction_of_a_row():
    assert cd_reduction({"cd_um_without_cc": 200.0, "cd_um_with_cc": 50.0}) == 75.0
    assert math.isnan(cd_reduction({"cd_um_without_cc": 200.0}))
    paper = reference_table1()[("model_eye", "T2", "S2")]
    assert cd_reduction(paper) == pytest.approx(73.3, abs=0.05)     # seed 000's Table 1


def test_trajectory_reference_is_the_pipelines_own_figure():
    # full resolution: at the reduced grid this registration is marginal (docs/notes.md); the
    # ideal world, where it succeeds (a failed one makes the MFME comparison below chaotic)
    scn = load(REGISTRATION_FILES / "model_eye_T2_S3.toml").model_copy(update={"world": "ideal"})
    acquirer = Acquirer()
    dense = run(scn, acquirer)
    evaluation = scn.evaluation.model_copy(update={"reference": "trajectory"})
    own = run(scn.model_copy(update={"evaluation": evaluation}), acquirer)
    assert own.figures["cd_um"] == own.figures["cd_um_trajectory"] == own.result.chamfer * 1e6
    assert own.figures["n_reference_points"] == own.figures["n_iioct_points"]
    assert dense.figures["n_reference_points"] > 10 * dense.figures["n_iioct_points"]
    # the registration is the same; only what it is measured against differs
    np.testing.assert_allclose(dense.result.T_target_source, own.result.T_target_source,
                               rtol=0, atol=1e-9)
    assert dense.figures["cd_um_trajectory"] == pytest.approx(own.figures["cd_um_trajectory"],
                                                              rel=1e-9)
    # fiducials picked in the 50 µm grid sit closer to the truth than in the 300 µm one
    assert dense.figures["mfme_um"] < own.figures["mfme_um"]


def test_same_seed_same_figures():
    scn = with_value(_reduced(load(REGISTRATION_FILES / "porcine_T2_S3.toml")),
                     "evaluation.reference", "trajectory")       # no dense reference scan
    a, b = run(scn, Acquirer()).figures, run(scn, Acquirer()).figures
    for k in ("cd_um", "mfme_um", "tre_um", "radius_oct_after_cc_mm", "radius_iioct_mm"):
        assert a[k] == pytest.approx(b[k], rel=1e-9)
    other = run(scn.model_copy(update={"seed": 1}), Acquirer()).figures
    assert other["cd_um"] != a["cd_um"]


def test_rerun_recording_verifies(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    assert rerun, "the rerun CLI ships with rerun-sdk"
    subprocess.run([rerun, "analytics", "disable"], capture_output=True)
    scn = _own_reference(_reduced(load(REGISTRATION_FILES / "model_eye_T2_S3.toml")))
    rec = make_recorder("save", "test", tmp_path / "recording.rrd")
    run(scn, Acquirer(), rec)
    rec.close()
    out = subprocess.run([rerun, "rrd", "verify", str(tmp_path / "recording.rrd")],
                         capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_for_port(port: int, seconds: float = 20.0) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise TimeoutError(f"nothing listens on port {port} after {seconds} s")


def _stop_sink(server: subprocess.Popen) -> None:
    """Ctrl-C the sink (it finishes its file), again if it is still busy with a loaded
    machine's backlog after 30 s; killed after 120 s in all."""
    for wait in (30, 90):
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=wait)
            return
        except subprocess.TimeoutExpired:
            continue
    server.kill()
    raise AssertionError("the rerun sink did not finish its file within 120 s of Ctrl-C")


def test_rerun_spawn_streams_to_a_listening_viewer(tmp_path):
    """--rerun spawn without a display: a headless ``rerun --save`` sink stands in for the
    viewer on the port; spawn connects to it and the run's entities arrive."""
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    port, sink = _free_port(), tmp_path / "spawned.rrd"
    server = subprocess.Popen([rerun, "--port", str(port), "--save", str(sink)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait_for_port(port)
        rec = make_recorder("spawn", "spawned", None, port=port)
        run(_own_reference(_reduced(load(REGISTRATION_FILES / "model_eye_T2_S3.toml"))),
            Acquirer(), rec)
        rec.close()
    finally:
        _stop_sink(server)
    out = subprocess.run([rerun, "rrd", "print", str(sink)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr[-2000:]
    for entity in ("/world/eye/eye/retina", "/clouds/iioct", "/clouds/oct_registered", "/oct/bscan",
                   "/metrics/cd_um"):
        assert f" {entity} " in out.stdout, entity


def test_a_failed_run_leaves_no_recording(tmp_path):
    rec = make_recorder("save", "failed", tmp_path / "recording.rrd")
    rec.points("/clouds/iioct", np.zeros((3, 3)))
    rec.discard()
    assert not (tmp_path / "recording.rrd").exists()


def test_sweep_recordings_verify(tmp_path):
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent))
    runs = [replace(r, scenario=_own_reference(r.scenario.model_copy(update={
                "oct": r.scenario.oct.model_copy(update={"grid": (128, 32)})})))
            for r in plan_runs(SweepFilter(trajectories=("T2",), spacings=("S3",),
                                           eyes=("model_eye",), cc=(True,)))]
    sweep(runs, tmp_path, rerun="save")
    files = [tmp_path / "sweep.rrd", tmp_path / runs[0].name / "recording.rrd"]
    out = subprocess.run([rerun, "rrd", "verify", *map(str, files)], capture_output=True,
                         text=True)
    assert out.returncode == 0, out.stderr[-2000:]
