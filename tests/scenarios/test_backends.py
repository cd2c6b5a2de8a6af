"""The batch engine's backends (this process, a local pool, Ray), its run folders and resume:
runs of one share go to one worker, a SIGKILLed driver or worker loses no finished run and
leaves no corrupt file, the resumed table equals an uninterrupted one, and the figures do not
depend on the number of workers. A cheap fake executor (tests/fakes/batch_fakes.py) drives
the mechanics; one small real registration sweep checks the real executor across workers."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import pytest

FAKES = Path(__file__).parents[1] / "fakes"
sys.path.insert(0, str(FAKES))

from batch_fakes import events, fake, plan  # noqa: E402

from scenarios.backends import Serial, groups  # noqa: E402
from scenarios.batch import Outcome, Planned, run_plan  # noqa: E402
from scenarios.errors import ConfigurationError  # noqa: E402
from scenarios.pool import Pool  # noqa: E402
from scenarios.runfolder import recover  # noqa: E402

N = 8                      # runs per fake plan, two per share


def _table(out: Path) -> str:
    return (out / "t.csv").read_text()


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory) -> str:
    """The table of the fake plan run whole, in this process."""
    base = tmp_path_factory.mktemp("whole")
    run_plan(plan(N), base / "out", fake(base), "t.csv")
    return _table(base / "out")


# --- grouping ---------------------------------------------------------------------------------

def test_groups_keep_a_share_together_largest_first_and_halve_for_idle_workers():
    tasks = list(enumerate(plan(7, per_share=3)))              # shares 0, 0, 0, 1, 1, 1, 2
    assert [[i for i, _ in g] for g in groups(tasks, 2)] == [[0, 1, 2], [3, 4, 5], [6]]
    assert [[i for i, _ in g] for g in groups(tasks[:3], 2)] == [[0, 1], [2]]
    alone = [(i, replace(p, share=None)) for i, p in tasks[:3]]
    assert len(groups(alone, 1)) == 3


# --- pool -------------------------------------------------------------------------------------

def test_pool_runs_a_share_in_one_worker_with_one_executor_and_matches_serial(
        tmp_path, uninterrupted):
    calls = []
    run_plan(plan(N), tmp_path / "out", fake(tmp_path, pause=0.05), "t.csv",
             backend=Pool(2), progress=lambda done, name: calls.append((done, name)))
    assert _table(tmp_path / "out") == uninterrupted
    log = events(tmp_path)
    ran = {name: pid for kind, name, *pid in (e for e in log if e[0] == "run") for pid in pid}
    for share in range(N // 2):
        assert ran[f"r{2 * share}"] == ran[f"r{2 * share + 1}"]         # one worker per share
    assert len({e[1] for e in log if e[0] == "build"}) == 2            # two workers
    assert sum(e[0] == "build" for e in log) == N // 2                 # one executor per share
    assert calls[0] == (0, "") and [d for d, _ in calls[1:]] == list(range(1, N + 1))
    assert not [p.name for p in (tmp_path / "out").iterdir() if p.name.startswith(".")]


def test_a_killed_pool_worker_is_a_lost_record_that_resume_runs_again(tmp_path, uninterrupted):
    out = tmp_path / "out"
    rows = run_plan(plan(N), out, fake(tmp_path, die_at="r3"), "t.csv", backend=Pool(2))
    lost = {r["run"]: r["status"] for r in rows if r["status"] != "ok"}
    assert lost == {"r3": "failed: worker died (killed by signal 9)"}
    record = json.loads((out / "r3" / "result.json").read_text())
    assert record["lost"] and record["seed"] == 3 and "numpy" in record["versions"]
    run_plan(plan(N), out, fake(tmp_path), "t.csv", backend=Pool(2), resume=True)
    assert _table(out) == uninterrupted
    assert [e[1] for e in events(tmp_path) if e[0] == "run"].count("r3") == 1   # once, whole


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


DRIVER = """
import sys
sys.path.insert(0, {fakes!r})
from pathlib import Path
from batch_fakes import fake, plan
from scenarios.batch import run_plan
from scenarios.pool import Pool
from scenarios.raycluster import Ray

if __name__ == "__main__":
    run_plan(plan({n}), Path({out!r}), fake(Path({log!r}), pause={pause}), "t.csv",
             backend={backend})
"""


def _kill_driver_after(tmp_path: Path, backend: str, finished: int = 3) -> Path:
    """Start a driver of the fake plan in a subprocess, SIGKILL it once ``finished`` runs
    are on disk, wait until its workers are gone; the out folder."""
    out = tmp_path / "out"
    script = tmp_path / "driver.py"
    script.write_text(DRIVER.format(fakes=str(FAKES), n=N, out=str(out), log=str(tmp_path),
                                    pause=0.3, backend=backend))
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 90
    while len(list(out.glob("*/result.json"))) < finished:
        assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
        assert time.monotonic() < deadline, "the driver finished no runs in time"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    proc.stderr.close()
    workers = {int(e[2]) for e in events(tmp_path) if e[0] == "run"}
    deadline = time.monotonic() + 30
    while any(map(_alive, workers)):
        assert time.monotonic() < deadline, "workers outlived their driver"
        time.sleep(0.1)
    return out


def _check_whole(out: Path) -> None:
    """Every visible file of ``out`` is whole: the table parses, every run folder holds a
    record that parses and the executor's file."""
    list(csv.DictReader(_table(out).splitlines()))
    for folder in (p for p in out.iterdir() if p.is_dir() and not p.name.startswith(".")):
        assert json.loads((folder / "result.json").read_text())["status"] == "ok"
        assert len((folder / "draws.txt").read_text().split()) == 3


def test_a_sigkilled_pool_driver_loses_no_run_and_resumes_to_the_same_table(
        tmp_path, uninterrupted):
    out = _kill_driver_after(tmp_path, "Pool(2)")
    _check_whole(out)
    finished = {p.parent.name for p in out.glob("*/result.json")}
    assert 3 <= len(finished) < N
    run_plan(plan(N), out, fake(tmp_path), "t.csv", backend=Pool(2), resume=True)
    assert _table(out) == uninterrupted
    reran = [e[1] for e in events(tmp_path) if e[0] == "run"]
    assert not finished & set(reran[-(N - len(finished)):])          # finished: not run again


# --- Ray --------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_ray():
    """A local Ray with 2 CPUs whose workers can import the fake executor; its address."""
    ray = pytest.importorskip("ray")
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(FAKES), old]))
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="warning")
    yield ray.get_runtime_context().gcs_address
    ray.shutdown()
    if old is None:
        os.environ.pop("PYTHONPATH")
    else:
        os.environ["PYTHONPATH"] = old


def test_a_killed_ray_worker_is_retried_and_the_table_is_whole(tmp_path, local_ray,
                                                                 uninterrupted):
    from scenarios.raycluster import Ray

    run_plan(plan(N), tmp_path / "out", fake(tmp_path, die_at="r3"), "t.csv", backend=Ray(2))
    assert _table(tmp_path / "out") == uninterrupted
    log = events(tmp_path)
    ran = {e[1]: e[2] for e in log if e[0] == "run"}
    assert ran["r0"] == ran["r1"] and ran["r4"] == ran["r5"]          # one actor per share
    assert (tmp_path / "died").read_text() != ran["r3"]               # a restarted actor


def test_a_sigkilled_ray_driver_loses_no_run_and_resumes_to_the_same_table(
        tmp_path, local_ray, uninterrupted):
    from scenarios.raycluster import Ray

    out = _kill_driver_after(tmp_path, f"Ray(2, address={local_ray!r})")
    _check_whole(out)
    run_plan(plan(N), out, fake(tmp_path), "t.csv", backend=Ray(2), resume=True)
    assert _table(out) == uninterrupted


# --- run folders and resume -------------------------------------------------------------------

def test_resume_skips_recorded_runs_and_refuses_records_of_another_scenario(tmp_path):
    out = tmp_path / "out"
    run_plan(plan(4), out, fake(tmp_path), "t.csv")
    run_plan(plan(4), out, fake(tmp_path), "t.csv", resume=True)
    assert len([e for e in events(tmp_path) if e[0] == "run"]) == 4
    changed = plan(4)
    changed[1] = replace(changed[1], scenario=changed[2].scenario)     # r1 now seed 2
    with pytest.raises(ConfigurationError, match="records of another.*--overwrite"):
        run_plan(changed, out, fake(tmp_path), "t.csv", resume=True)
    run_plan(changed, out, fake(tmp_path), "t.csv", resume=True, overwrite=True)
    assert [e[1] for e in events(tmp_path) if e[0] == "run"][4:] == ["r1"]
    assert json.loads((out / "r1" / "result.json").read_text())["seed"] == 2
    with pytest.raises(ConfigurationError, match="planned twice"):
        run_plan(plan(2) + plan(1), out, fake(tmp_path), "t.csv", overwrite=True)


def test_a_run_is_staged_until_it_finishes_and_a_bug_leaves_nothing(tmp_path):
    out = tmp_path / "out"
    seen = []

    def execute(scn, folder, recorder):
        seen.append((folder, (out / "r0").exists()))
        (folder / "f.txt").write_text("x")
        if len(seen) == 2:
            raise RuntimeError("a bug")
        return Outcome({"x": 1.0})

    (scn,) = [p.scenario for p in plan(1)]
    run_plan([Planned("r0", scn, {"run": "r0"})], out, execute, "t.csv")
    assert seen[0] == (out / ".partial" / "r0", False)
    with pytest.raises(RuntimeError, match="a bug"):
        run_plan([Planned("r0", scn, {"run": "r0"})], out, execute, "t.csv", overwrite=True)
    assert sorted(p.name for p in (out / "r0").iterdir()) == ["f.txt", "result.json"]
    assert not (out / ".partial" / "r0").exists()


@pytest.mark.parametrize("finished", [True, False])
def test_a_swap_cut_short_is_finished_or_undone(tmp_path, finished):
    for where, text in ((".replaced/r0", "old"), (".partial/r0", "new")):
        (tmp_path / where).mkdir(parents=True)
        (tmp_path / where / "f.txt").write_text(text)
    if finished:
        (tmp_path / ".partial/r0/result.json").write_text("{}")
    (tmp_path / ".t.csv.abc.tmp").write_text("half")
    recover(tmp_path)
    assert (tmp_path / "r0" / "f.txt").read_text() == ("new" if finished else "old")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r0"]


# --- a real registration sweep ----------------------------------------------------------------

@pytest.mark.slow
def test_a_real_sweep_gives_the_same_figures_in_one_worker_or_two(tmp_path):
    """Two runs sharing one acquisition: in one process they share it, on two workers each
    makes its own (the group is halved for the idle worker); the figures agree exactly."""
    from scenarios.registration.sweep import SweepFilter, plan_runs, sweep

    sets = ['world="ideal"', "oct.grid=[128, 32]", 'trajectory.source="acquired"',
            'evaluation.reference="trajectory"']
    runs = plan_runs(SweepFilter(trajectories=("T2",), spacings=("S3",), eyes=("model_eye",)),
                     sets=sets)
    assert len(runs) == 2 and runs[0].share == runs[1].share
    one = sweep(runs, tmp_path / "one")
    two = sweep(runs, tmp_path / "two", backend=Pool(2))

    def figures(row):                                   # NaN == NaN as text
        return json.dumps({k: v for k, v in row.items() if not k.startswith("t_")})

    assert [figures(r) for r in one] == [figures(r) for r in two]
    for r in runs:
        a, b = (json.loads((tmp_path / d / r.name / "result.json").read_text())
                for d in ("one", "two"))
        assert a.pop("timings_s").keys() == b.pop("timings_s").keys()
        assert figures(a.pop("row")) == figures(b.pop("row")) and a == b
    assert [r["status"] for r in two] != ["failed"] * 2


# --- Serial is the default of the Python API ----------------------------------------------------

def test_serial_runs_here_a_share_after_another_with_one_executor_each(tmp_path):
    mixed = plan(5)                                              # shares 0, 0, 1, 1, 2
    mixed = [mixed[0], mixed[2], mixed[1], mixed[3], replace(mixed[4], share=None)]
    rows = run_plan(mixed, tmp_path / "out", fake(tmp_path), "t.csv", backend=Serial())
    log = events(tmp_path)
    assert [e[1] for e in log if e[0] == "run"] == ["r0", "r1", "r2", "r3", "r4"]
    assert {e[-1] for e in log} == {str(os.getpid())}
    assert sum(e[0] == "build" for e in log) == 3           # one per share, one standing
    assert [r["run"] for r in rows] == ["r0", "r2", "r1", "r3", "r4"]    # the plan's order


def test_a_table_is_rebuilt_from_every_run_folder(tmp_path):
    from scenarios.batch import rebuild_table

    run_plan(plan(3), tmp_path, fake(tmp_path), "t.csv")
    whole = _table(tmp_path)
    lines = whole.splitlines()
    (tmp_path / "t.csv").write_text("\n".join(lines[:2]) + "\n")    # the driver died here
    rebuild_table(tmp_path, "t.csv")
    assert _table(tmp_path) == whole


# --- the CLI's engine options ---------------------------------------------------------------------

def _eyesim(monkeypatch, *args) -> int:
    from scenarios.cli import main

    monkeypatch.setattr(sys, "argv", ["eyesim", *map(str, args)])
    with pytest.raises(SystemExit) as info:
        main()
    return info.value.code


@pytest.mark.parametrize("args, where", [
    (("--workers", "0"), "--workers"), (("--backend", "dask"), "--backend"),
    (("--address", "auto"), "--address"), (("--seeds", "0"), "--seeds"),
    (("--seeds", "1,1"), "--seeds"), (("--seeds", "x"), "--seeds"),
    (("--seed", "1", "--seeds", "2"), "--seeds"),
])
def test_bad_engine_options_exit_2_before_any_work(tmp_path, monkeypatch, capsys, args, where):
    assert _eyesim(monkeypatch, "sweep", "--out", tmp_path / "s", *args) == 2
    err = capsys.readouterr().err
    assert where in err and "Traceback" not in err
    assert not (tmp_path / "s").exists()


def test_study_and_ablation_take_the_engine_options(monkeypatch, capsys):
    for command in ("sweep", "study", "ablation"):
        assert _eyesim(monkeypatch, command, "--help") == 0
        text = capsys.readouterr().out
        assert all(o in text for o in ("--workers", "--backend", "--address", "--resume"))


def test_ray_missing_is_a_clear_error(monkeypatch):
    import scenarios.raycluster as raycluster
    from scenarios.choose import make_backend

    monkeypatch.setattr(raycluster, "find_spec", lambda name: None)
    with pytest.raises(ConfigurationError, match=r"eyesim\[ray\]"):
        make_backend("ray", 2)
    assert isinstance(make_backend("pool", 1), Serial)


# --- Monte Carlo plans and Table 1 over seeds -------------------------------------------------

def test_seeds_repeat_every_configuration_with_one_share_per_eye_and_seed():
    from scenarios.registration.sweep import SweepFilter, parse_seeds, plan_runs

    assert parse_seeds("3") == [0, 1, 2] and parse_seeds("0,5") == [0, 5]
    for bad in ("0", "1,1", "-1", "a", "", "1,"):
        with pytest.raises(ConfigurationError, match="--seeds"):
            parse_seeds(bad)
    runs = plan_runs(SweepFilter(), seeds=[0, 1])
    assert len(runs) == 48 and len({r.name for r in runs}) == 48
    assert {r.labels["seed"] for r in runs} == {0, 1} and len({r.share for r in runs}) == 4
    with pytest.raises(ConfigurationError, match="--seed or --seeds"):
        plan_runs(SweepFilter(), seed=3, seeds=[0])


def test_table1_over_seeds_gives_mean_ci_median_iqr_and_failed_share(tmp_path):
    import numpy as np
    from scipy import stats

    from scenarios.io import write_csv
    from scenarios.registration.report import write_report
    from scenarios.registration.sweep import COLUMNS

    cd = [20.0, 21.0, 23.0, 22.0, 24.0, 26.0]
    tre_off = [30.0, 31.0, 32.0, 33.0, 34.0, 3000.0]                  # one failed registration
    rows = []
    for s in range(6):
        for cc in (False, True):
            rows.append({"run": f"r{s}{cc}", "eye": "model_eye", "trajectory": "T1",
                         "spacing": "S1", "cc": cc, "world": "ideal", "seed": s,
                         "status": "ok", "tre_um": 25.0 + s if cc else tre_off[s],
                         "mfme_um": 30.0 + s, "cd_um": cd[s] if cc else 200.0 + s,
                         "cd_floor_um": 20.0, "radius_iioct_mm": 9.4,
                         "radius_oct_before_cc_mm": 20.9, "radius_oct_after_cc_mm": 9.4})
    write_csv(tmp_path / "sweep.csv", rows, COLUMNS)
    text = write_report(tmp_path).read_text()
    half = stats.t.interval(0.95, 5, loc=0, scale=stats.sem(cd))[1]
    assert f"{np.mean(cd):.1f} ± {half:.1f}" in text
    assert "32.5 (IQR 31.2–33.8)" in text                            # true TRE w/o CC: median
    assert "heavy-tailed true TRE w/o CC." in text and "| 6/6 |" in text
    assert "| 1/6 | 0/6 |" in text                                     # failed w/o CC, CC
    first = next(csv.DictReader((tmp_path / "table1.csv").read_text().splitlines()))
    assert float(first["cd_um_with_cc"]) == pytest.approx(np.mean(cd))
    assert float(first["cd_um_with_cc_ci95"]) == pytest.approx(half)
    assert float(first["failed_without_cc"]) == pytest.approx(1 / 6)


# --- threads per worker -------------------------------------------------------------------------

def test_a_worker_holds_blas_and_openmp_to_its_share_of_the_cores():
    """N pool workers split the cores (at least one thread each); limit_threads sets every
    loaded OpenBLAS to that count (its setter returns the count it replaces) and exports it
    for libraries loaded later. In a subprocess: this one keeps its threads."""
    from scenarios.backends import cores
    from scenarios.threads import share

    assert share(1) == cores() and share(cores()) == 1 and share(10 * cores()) == 1
    code = ("import os, numpy, scipy.linalg\n"
            "from octreg._cpd_blas import blas_controls\n"
            "from scenarios.threads import limit_threads\n"
            "limit_threads(1)\n"
            "controls = blas_controls()\n"
            "print(len(controls), [c[2](1) for c in controls], os.environ['OMP_NUM_THREADS'])")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split(maxsplit=1)
    assert int(out[0]) >= 1                                   # numpy's OpenBLAS at least
    assert out[1].strip() == f"{[1] * int(out[0])} 1"
