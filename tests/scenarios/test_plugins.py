"""``pipeline.method``: built-ins, entry points and module:function plugins; bad names are
schema errors with the valid choices; every method runs under ``pipeline.timeout_s``; a plugin
written outside the project runs through ``eyesim run`` and ``eyesim leaderboard``."""

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from octreg import Landmarks, MethodError, SurfaceCloud, baselines
from scenarios.errors import ScenarioError
from scenarios.overrides import with_value
from scenarios.registration import methods
from scenarios.registration.methods import call_with_timeout, load_method, method_spec
from scenarios.registration.runner import registered
from scenarios.registration.specs import resolve
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES

SCENARIO = REGISTRATION_FILES / "model_eye_T2_S3.toml"


def test_builtins_and_installed_baselines_resolve():
    assert load_method("icp") is None and load_method("cpd") is None
    assert {"o3d_icp", "gicp", "fpfh_ransac"} <= set(methods.installed())
    assert load_method("gicp") is baselines.gicp
    assert load_method("octreg.baselines:o3d_icp") is baselines.o3d_icp


@pytest.mark.parametrize("name, words", [
    ("no_such_method", "o3d_icp"),                      # the valid choices are listed
    ("no_such_module_xyz:f", "cannot import"),
    ("json:no_such_function", "has no"),
    ("math:pi", "expected a callable"),
])
def test_a_bad_method_is_a_schema_error_with_the_choices(name, words):
    with pytest.raises(ScenarioError, match="pipeline.method") as info:
        with_value(load(SCENARIO), "pipeline.method", name)
    assert words in str(info.value)


def test_params_are_refused_for_a_builtin_method():
    with pytest.raises(ScenarioError, match="pipeline.icp"):
        with_value(load(SCENARIO), "pipeline.params", {"max_distance_um": 30.0})


def test_method_keys_reach_the_specs():
    scn = with_value(with_value(load(SCENARIO), "pipeline.method", "gicp"),
                     "pipeline.params", {"max_distance_um": 30.0})
    spec = resolve(with_value(scn, "pipeline.timeout_s", 5.0)).method
    assert spec.function is baselines.gicp and spec.arguments == {"max_distance_um": 30.0}
    assert spec.timeout == 5.0


def test_the_deadline_stops_a_method_in_the_main_thread_and_restores_the_alarm():
    before = signal.getsignal(signal.SIGALRM)
    t0 = time.perf_counter()
    with pytest.raises(MethodError, match="ran past pipeline.timeout_s = 0.2 s"):
        call_with_timeout(lambda: time.sleep(30), 0.2, "sleeper")
    assert time.perf_counter() - t0 < 20                     # not the whole sleep
    assert signal.getsignal(signal.SIGALRM) is before
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)
    assert call_with_timeout(lambda: 7, 5.0, "quick") == 7


def test_the_deadline_stops_a_method_off_the_main_thread():
    box = {}

    def worker():
        try:
            call_with_timeout(lambda: time.sleep(30), 0.2, "sleeper")
        except MethodError as exc:
            box["error"] = str(exc)

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join(20)
    assert "ran past" in box.get("error", "")
    with pytest.raises(ZeroDivisionError):                   # errors still reach the caller
        methods._on_thread(lambda: 1 / 0, 5.0, "x")


def _cloud(shift=0.0):
    rng = np.random.default_rng(0)
    p = rng.normal(size=(200, 3)) * 1e-3
    return SurfaceCloud(p + shift, Landmarks(p[0] + shift, p[1] + shift), p[2:5] + shift)


def _specs(name, function, timeout=5.0):
    return SimpleNamespace(method=method_spec(name, {}, timeout), pipeline=None) \
        if function is None else SimpleNamespace(
            method=methods.MethodSpec(name, function, "{}", timeout), pipeline=None)


def test_a_run_registers_with_its_plugin_under_its_timeout():
    src, tgt = _cloud(), _cloud(1e-3)
    T = np.eye(4)
    T[:3, 3] = 1e-3
    res = registered(_specs("shift", lambda s, t, p: T), src, tgt)
    assert res.mfme == pytest.approx(0.0, abs=1e-12) and res.method == "shift"
    with pytest.raises(MethodError, match="'slow' ran past"):
        registered(_specs("slow", lambda s, t, p: time.sleep(30), 0.2), src, tgt)


# --- a plugin from outside the project, through the command line (end to end) -----------------

PLUGIN = '''
import open3d as o3d
import octreg

def fovea_icp(source, target, params):
    T = octreg.initial_alignment(source.points, source.landmarks, target.landmarks,
                                 octreg.fit_sphere(source.points),
                                 octreg.fit_sphere(target.points))
    src, tgt = (o3d.geometry.PointCloud(o3d.utility.Vector3dVector(c.points))
                for c in (source, target))
    distance = params.get("max_distance_um", 100.0) * 1e-6
    return o3d.pipelines.registration.registration_icp(src, tgt, distance, T).transformation

def broken(source, target, params):
    return [[1.0, 2.0], [3.0, 4.0]]
'''

FAST = ['--set', 'world="ideal"', '--set', 'evaluation.reference="trajectory"']


def _eyesim(tmp_path: Path, *args):
    (tmp_path / "extplugin.py").write_text(PLUGIN)
    env = os.environ | {"PYTHONPATH": str(tmp_path)}
    return subprocess.run([sys.executable, "-c", "from scenarios.cli import main; main()",
                           *args], capture_output=True, text=True, env=env, cwd=tmp_path)


@pytest.mark.slow
def test_an_outside_plugin_runs_through_eyesim_run(tmp_path: Path):
    out = _eyesim(tmp_path, "run", str(SCENARIO), "--out", str(tmp_path / "r"), *FAST,
                  "--set", "pipeline.method=extplugin:fovea_icp")
    assert out.returncode == 0, out.stderr[-2000:]
    data = json.loads((tmp_path / "r" / "result.json").read_text())
    assert data["method"] == "extplugin:fovea_icp"
    assert 0 < data["tre_um"] < 1000 and data["cd_um"] >= data["cd_floor_um"] * 0.9


@pytest.mark.slow
def test_an_outside_plugin_and_a_broken_one_appear_on_the_leaderboard(tmp_path: Path):
    out = _eyesim(tmp_path, "leaderboard", "--methods", "extplugin:fovea_icp,extplugin:broken",
                  "--eye", "model_eye", "--trajectory", "T2", "--spacing", "S3",
                  "--workers", "1", "--out", str(tmp_path / "lb"), *FAST)
    assert out.returncode == 0, out.stderr[-2000:]
    with open(tmp_path / "lb" / "leaderboard.csv") as fh:
        rows = {r["method"]: r for r in csv.DictReader(fh)}
    assert float(rows["extplugin:fovea_icp"]["tre_um"]) > 0
    assert rows["extplugin:broken"]["status"].startswith("failed")
    assert "expected a (4, 4) T_target_source" in rows["extplugin:broken"]["status"]
    report = (tmp_path / "lb" / "leaderboard.md").read_text()
    assert "| extplugin:fovea_icp |" in report and "1 (100%)" in report
    assert (tmp_path / "lb" / "leaderboard.png").read_bytes()[:4] == b"\x89PNG"
