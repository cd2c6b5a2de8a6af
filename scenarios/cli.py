"""The ``eyesim`` command line. Errors become one message and exit code 2, never a traceback."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    ProgressColumn,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table
from rich.text import Text

from .errors import ConfigurationError, ScenarioError
from .io import versions, write_result
from .runfolder import RUN_ERRORS

RERUN_MODES = ("save", "spawn", "off")

# rich_markup_mode=None: help strings are plain text, so "[x,y,z]" or "[default: ...]" in them
# is printed, not taken for markup
app = typer.Typer(add_completion=False, no_args_is_help=True, rich_markup_mode=None,
                  help="eyesim: simulation testbed for robot-assisted vitreoretinal surgery.")
console = Console()
err_console = Console(stderr=True)

EYES = ("model_eye", "porcine")
DESIGNS = ("T1:S1", "T1:S3", "T2:S3", "T3:S1", "T3:S2", "T3:S3", "R1:S2", "R1:S3")

# the batch engine's options, shared by sweep, study and ablation
WORKERS = typer.Option(None, min=1, help="Workers: local processes (pool) or Ray actors; "
                                         "default every core (with --address: every CPU of "
                                         "the cluster). 1: in this process.")
BACKEND = typer.Option("pool", help="pool (local processes) or ray (pip install "
                                    "'eyesim[ray]'; a local Ray unless --address).")
ADDRESS = typer.Option(None, help="An existing Ray cluster for --backend ray (e.g. auto or "
                                  "ray://host:10001); --out must be on a filesystem every node "
                                  "mounts at the same path.")
RESUME = typer.Option(False, help="Skip runs whose folders hold a record of the same scenario "
                                  "and seed (runs whose worker died are run again).")


@app.callback()
def _root() -> None:
    """eyesim: simulation testbed for robot-assisted vitreoretinal surgery."""


def _choices(text: str, valid: tuple[str, ...], option: str) -> tuple[str, ...]:
    """A comma-separated option checked against its valid values."""
    items = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in items if v not in valid]
    if bad or not items:
        raise typer.BadParameter(f"expected a comma-separated list of {', '.join(valid)}; "
                                 f"got {text!r}", param_hint=option)
    return items


def _rerun_mode(mode: str) -> str:
    if mode not in RERUN_MODES:
        raise typer.BadParameter(f"expected one of {', '.join(RERUN_MODES)}; got {mode!r}",
                                 param_hint="--rerun")
    return mode


@app.command()
def validate(files: list[Path] = typer.Argument(..., help="Scenario TOML files.")):
    """Check scenario files against the schema; print every problem at once."""
    from .schema import load

    problems = 0
    for f in files:
        try:
            load(f)
            console.print(f"[green]ok[/] {f}")
        except ScenarioError as exc:
            problems += 1
            err_console.print(escape(str(exc)))
    if problems:
        raise typer.Exit(2)


@app.command("run")
def run_cmd(file: Path = typer.Argument(..., help="A scenario TOML file (registration or "
                                                    "calibration)."),
            out: Path = typer.Option(None, help="Output folder (default runs/<file stem>)."),
            seed: int = typer.Option(None, help="Override the scenario's seed."),
            set_: list[str] = typer.Option([], "--set", help="KEY=VALUE override "
                                                            "(repeatable)."),
            rerun: str = typer.Option("off", help="Rerun recording: save, spawn or off."),
            overwrite: bool = typer.Option(False, help="Replace the results a folder holds.")):
    """Run one scenario; write result.json (and recording.rrd): a registration (seed 000) or,
    for kind = "calibration", a calibration and targeting run (seed 001) with its report."""
    _run_file(file, out, seed, set_, rerun, overwrite, None)


@app.command()
def calibrate(file: Path = typer.Argument(..., help="A calibration scenario TOML file."),
              out: Path = typer.Option(None, help="Output folder (default runs/<file stem>)."),
              seed: int = typer.Option(None, help="Override the scenario's seed."),
              set_: list[str] = typer.Option([], "--set", help="KEY=VALUE override "
                                                              "(repeatable)."),
              rerun: str = typer.Option("off", help="Rerun recording: save, spawn or off."),
              overwrite: bool = typer.Option(False, help="Replace the results a folder "
                                                         "holds.")):
    """Seed 001: calibrate the OCT to the robot, reach the targets, write Tables I-II."""
    _run_file(file, out, seed, set_, rerun, overwrite, "calibration")


def _run_file(file: Path, out: Path | None, seed: int | None, sets: list[str], rerun: str,
              overwrite: bool, kind: str | None) -> None:
    from .batch import Planned, check_unused, run_one
    from .io import check_writable

    mode = _rerun_mode(rerun)
    scn = _scenario(file, seed, sets)
    if kind is not None and scn.kind != kind:
        raise ConfigurationError(f"{file}: expected a scenario of kind {kind!r}, got "
                                 f"{scn.kind!r}")
    out = out or Path("runs") / file.stem
    check_writable(out)                          # before any simulation
    check_unused([out], overwrite)
    kept = []
    with console.status(f"running {scn.name}") as status:
        row = run_one(Planned(file.stem, scn), out, _executor(scn, status, kept), mode)
    if row["status"].startswith("failed"):
        err_console.print(f"[bold red]error:[/] {escape(row['status'])} (record: "
                          f"{escape(str(out / 'result.json'))})")
        raise typer.Exit(2)
    _print_run(scn, kept[0], out)
    console.print(f"wrote {out / 'result.json'}")


def _scenario(file: Path, seed: int | None, sets: list[str]):
    """The scenario of ``file`` with ``--seed`` and every ``--set`` applied and validated."""
    from .overrides import apply_sets, with_value
    from .schema import load

    scn = load(file)
    if seed is not None:
        scn = with_value(scn, "seed", seed)
    return apply_sets(scn, sets)


def _executor(scn, status, kept: list):
    if scn.kind == "calibration":
        from .calibration.execute import executor

        return executor(lambda msg: status.update(f"{scn.name}: {msg}"), keep=kept)
    from .registration.execute import executor

    return executor(picture=True, keep=kept)


def _print_run(scn, output, out: Path) -> None:
    if scn.kind == "calibration":
        from .calibration.runner import summary_markdown

        console.print(summary_markdown(output.figures))
        console.print(f"report: {out / 'report.md'}")
    else:
        console.print(_run_table(output.figures))
        console.print(f"picture: {out / 'registration.png'}")


def _run_table(f: dict) -> Table:
    t = Table(title=f["scenario"]["name"])
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_row("world", str(f.get("world", "")))
    for key in ("tre_um", "tre_reach_um", "mfme_um", "cd_um", "cd_floor_um",
                "segmentation_error_um",
                "radius_iioct_mm", "radius_oct_before_cc_mm", "radius_oct_after_cc_mm",
                "n_iioct_points", "acquisition_time_s", "eye_rotation_max_deg",
                "rcm_deviation_max_um", "tracking_error_rms_um", "eye_motion_rms_um"):
        t.add_row(key, f"{f[key]:.4g}" if f.get(key) is not None else "n/a")
    t.add_row("icp status", f["icp"]["status"])
    return t


@app.command()
def sweep(trajectory: str = typer.Option("T1,T2", help="Trajectories, comma-separated."),
          spacing: str = typer.Option("S1,S2,S3", help="Spacings, comma-separated."),
          eye: str = typer.Option(",".join(EYES), help="Eyes, comma-separated."),
          cc: str = typer.Option("off,on", help="Curvature correction: off, on or both."),
          out: Path = typer.Option(Path("runs/sweep"), help="Output folder."),
          seed: int = typer.Option(None, help="Override every scenario's seed."),
          seeds: str = typer.Option(None, help="Monte Carlo: every configuration once per "
                                               "seed, N (seeds 0..N-1) or a list 0,1,2; "
                                               "Table 1 gives mean ± 95 % CI."),
          rerun: str = typer.Option("off", help="Rerun recordings: save, spawn or off."),
          world: str = typer.Option(None, help="realistic or ideal (default: the files')."),
          set_: list[str] = typer.Option([], "--set", help="KEY=VALUE for every run "
                                                          "(repeatable)."),
          workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
          resume: bool = RESUME,
          overwrite: bool = typer.Option(False, help="Replace the results of run folders that "
                                                       "already hold some.")):
    """Seed 000's Table 1: T1/T2 x S1-S3 x CC off/on x both eyes, then report.md."""
    from .registration.report import write_report
    from .registration.sweep import parse_seeds, plan_runs
    from .registration.sweep import sweep as run_sweep
    from .registration.worlds import WORLDS

    if world is not None:
        if world not in WORLDS:
            raise typer.BadParameter(f"expected one of {', '.join(WORLDS)}, got {world!r}",
                                     param_hint="--world")
        set_ = [f'world="{world}"', *set_]
    many = None if seeds is None else parse_seeds(seeds)
    runs = plan_runs(_filter(trajectory, spacing, eye, cc), seed, sets=set_, seeds=many)
    mode = _rerun_mode(rerun)
    engine = _backend(backend, workers, address)
    rows = _with_progress("sweep", len(runs),
                          lambda progress: run_sweep(runs, out, mode, progress=progress,
                                                     overwrite=overwrite, resume=resume,
                                                     backend=engine))
    _summary(rows, write_report(out))


def _backend(name: str, workers: int | None, address: str | None):
    """The batch backend of --backend, --workers and --address (checked before any work)."""
    from .choose import make_backend

    return make_backend(name, workers, address)


def _filter(trajectory: str, spacing: str, eye: str, cc: str):
    from .registration.sweep import SweepFilter

    return SweepFilter(
        _choices(trajectory, ("T1", "T2"), "--trajectory"),
        _choices(spacing, ("S1", "S2", "S3"), "--spacing"),
        _choices(eye, EYES, "--eye"),
        tuple(v == "on" for v in _choices(cc, ("off", "on"), "--cc")))


@app.command()
def study(scenario: Path = typer.Option(..., help="The scenario file to study."),
          vary: list[str] = typer.Option(..., help="KEY=V1,V2,...: the one key the study "
                                                   "varies, e.g. calibration.n_points=4,9,20."),
          set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                          "(repeatable)."),
          repeats: int = typer.Option(1, help="Seeds per value (seed, seed + 1, ...)."),
          seed: int = typer.Option(None, help="Override the scenario's seed."),
          out: Path = typer.Option(Path("runs/study"), help="Output folder."),
          workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
          resume: bool = RESUME,
          overwrite: bool = typer.Option(False, help="Replace the results of run folders that "
                                                       "already hold some.")):
    """One scenario, one key varied over values (and seeds): study.csv, study.md, study.png
    (e.g. seed 001's target error against the number of calibration points)."""
    from .overrides import parse_assignment
    from .study import plan_study, run_study, write_study_report

    if len(vary) > 1:
        raise typer.BadParameter(f"a study varies one key, got {len(vary)}: {', '.join(vary)}; "
                                 "fix the others with --set KEY=VALUE or run one study per key",
                                 param_hint="--vary")
    scn = _scenario(scenario, seed, set_)
    key, values = parse_assignment(vary[0], many=True)
    runs = plan_study(scn, key, values, repeats)              # every scenario checked first
    engine = _backend(backend, workers, address)
    rows = _with_progress("study", len(runs),
                          lambda progress: run_study(runs, key, out, progress=progress,
                                                     overwrite=overwrite, resume=resume,
                                                     backend=engine))
    _summary(rows, write_study_report(out, rows, key))


@app.command()
def ablation(file: Path = typer.Argument(..., help="A registration scenario TOML file."),
             seeds: int = typer.Option(1, help="Seeds per variant (seed, seed + 1, ...)."),
             set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                             "(repeatable)."),
             seed: int = typer.Option(None, help="Override the scenario's seed."),
             out: Path = typer.Option(Path("runs/ablation"), help="Output folder."),
             workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
             resume: bool = RESUME,
             overwrite: bool = typer.Option(False, help="Replace the results of run folders "
                                                          "that already hold some.")):
    """The scenario in the ideal world, with each realistic effect alone, and in the
    realistic world: ablation.csv and ablation.md (true TRE, MFME, CD and its floor)."""
    from .registration.ablation import plan_ablation, run_ablation, write_ablation_report

    scn = _scenario(file, seed, set_)
    if scn.kind != "registration":
        raise typer.BadParameter(f"expected a registration scenario, got kind {scn.kind!r}",
                                 param_hint="FILE")
    runs = plan_ablation(scn, seeds)
    engine = _backend(backend, workers, address)
    rows = _with_progress("ablation", len(runs),
                          lambda progress: run_ablation(runs, out, progress=progress,
                                                        overwrite=overwrite, resume=resume,
                                                        backend=engine))
    _summary(rows, write_ablation_report(out, rows, scn.name))


@app.command()
def leaderboard(methods: str = typer.Option(
                    "icp,icp_nocc,o3d_icp,gicp,fpfh_ransac,cpd",
                    help="Methods, comma-separated: icp (CC + ICP), icp_nocc, cpd, an "
                         "eyesim.methods entry point or package.module:function."),
                trajectory: str = typer.Option("T1,T2", help="Trajectories, comma-separated."),
                spacing: str = typer.Option("S1,S2,S3", help="Spacings, comma-separated."),
                eye: str = typer.Option(",".join(EYES), help="Eyes, comma-separated."),
                seeds: str = typer.Option("1", help="N (seeds 0..N-1) or a list 0,1,2."),
                set_: list[str] = typer.Option([], "--set", help="KEY=VALUE for every run "
                                                                "(repeatable)."),
                out: Path = typer.Option(Path("runs/leaderboard"), help="Output folder."),
                workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
                resume: bool = RESUME,
                overwrite: bool = typer.Option(False, help="Replace the results of run "
                                                           "folders that already hold some.")):
    """Every method over Table 1's configurations, on the same acquisitions: leaderboard.csv,
    leaderboard.md (true TRE, MFME, CD and its floor, time; 95 % CI over seeds) and
    leaderboard.png."""
    from .registration.leaderboard import plan_leaderboard, run_leaderboard
    from .registration.leaderboard import write_leaderboard_report
    from .registration.sweep import parse_seeds

    names = [m.strip() for m in methods.split(",") if m.strip()]
    flt = _filter(trajectory, spacing, eye, "on")
    runs = plan_leaderboard(names, flt, parse_seeds(seeds), sets=set_)    # all checked first
    engine = _backend(backend, workers, address)
    rows = _with_progress("leaderboard", len(runs),
                          lambda progress: run_leaderboard(runs, out, progress=progress,
                                                           overwrite=overwrite, resume=resume,
                                                           backend=engine))
    _summary(rows, write_leaderboard_report(out, rows))


@app.command()
def trajectories(scenario: Path = typer.Option(
                     Path("scenarios/files/registration/model_eye_T1_S1.toml"),
                     help="The scenario whose eye, rig and world every design runs in."),
                 designs: str = typer.Option(",".join(DESIGNS), help="NAME:SPACING items, "
                                             "comma-separated: T1, T2, T3, R1 or a CSV path, "
                                             "at S1, S2 or S3."),
                 seeds: str = typer.Option("3", help="N (seeds 0..N-1) or a list 0,1,2."),
                 set_: list[str] = typer.Option([], "--set", help="KEY=VALUE for every run "
                                                                 "(repeatable)."),
                 out: Path = typer.Option(Path("runs/trajectories"), help="Output folder."),
                 workers: int = WORKERS, backend: str = BACKEND, address: str = ADDRESS,
                 resume: bool = RESUME,
                 overwrite: bool = typer.Option(False, help="Replace the results of run "
                                                            "folders that already hold some.")):
    """Acquisition time against true TRE for the scan designs, over seeds: designs.csv,
    designs.md and designs.png."""
    from .registration.designs import parse_designs, plan_designs, run_designs
    from .registration.designs import write_designs_report
    from .registration.sweep import parse_seeds

    runs = plan_designs(_scenario(scenario, None, set_), parse_designs(designs),
                        parse_seeds(seeds))
    engine = _backend(backend, workers, address)
    rows = _with_progress("trajectories", len(runs),
                          lambda progress: run_designs(runs, out, progress=progress,
                                                       overwrite=overwrite, resume=resume,
                                                       backend=engine))
    _summary(rows, write_designs_report(out, rows))


@app.command()
def fig8(alpha: str = typer.Option("2,0.0003,0.00005", help="CPD alphas per µm², "
                                   "comma-separated; an [x,y,z] triple is per axis."),
         trajectory: str = typer.Option("T1", help="Trajectories, comma-separated."),
         spacing: str = typer.Option("S1", help="Spacings, comma-separated."),
         eye: str = typer.Option("model_eye", help="Eyes, comma-separated."),
         cc: str = typer.Option("off", help="CC under CPD: off or on (one value)."),
         set_: list[str] = typer.Option([], "--set", help="KEY=VALUE fixed for every run "
                                                         "(repeatable)."),
         seed: int = typer.Option(None, help="Override every scenario's seed."),
         out: Path = typer.Option(Path("runs/fig8"), help="Output folder."),
         overwrite: bool = typer.Option(False, help="Replace the results of run folders that "
                                                      "already hold some.")):
    """Seed 000's Fig. 8: nonrigid CPD over alpha beside CC + ICP; alpha.md and a slice
    through the fovea per run."""
    from .overrides import parse_assignment
    from .registration.fig8 import plan_alpha, run_alpha, write_alpha_report
    from .registration.sweep import shipped

    _, alphas = parse_assignment(f"alpha={alpha}", many=True)
    flt = _filter(trajectory, spacing, eye, cc)
    if len(flt.cc) != 1:
        raise typer.BadParameter("expected --cc off or --cc on (one value)", param_hint="--cc")
    scenarios = shipped(flt, seed, sets=set_)
    runs = plan_alpha(scenarios, alphas, flt.cc[0])                 # every value checked
    rows = _with_progress("alpha", len(runs),
                          lambda progress: run_alpha(runs, out, progress=progress,
                                                     overwrite=overwrite))
    _summary(rows, write_alpha_report(out, rows))


def _with_progress(label: str, total: int, work):
    """``work(progress)`` under one bar over all runs (runs/s, ETA); the engine calls
    progress(done, "") once before the work (done: runs resumed, not counted in the rate) and
    progress(done, name) as each run finishes."""
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
               _RateColumn(), _EtaColumn(), TimeElapsedColumn())
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(label, total=total, resumed=0)

        def progress(done: int, name: str) -> None:
            if name:
                bar.update(task, completed=done, description=f"{label}: {escape(name)}")
            else:                                   # the runs resumed: not in the rate
                bar.reset(task, total=total, completed=done, resumed=done)

        rows = work(progress)
        bar.update(task, description=label)
    return rows


def _rate(task) -> float | None:
    """Runs finished per second since the work started (resumed runs not counted)."""
    done = task.completed - task.fields.get("resumed", 0)
    return done / task.elapsed if done > 0 and task.elapsed else None


class _RateColumn(ProgressColumn):
    """Runs per second so far."""

    def render(self, task) -> Text:
        rate = _rate(task)
        return Text("– runs/s" if rate is None else f"{rate:.2f} runs/s")


class _EtaColumn(ProgressColumn):
    """Time left at the rate so far."""

    def render(self, task) -> Text:
        rate = _rate(task)
        if rate is None or task.total is None:
            return Text("ETA –")
        left = int(round((task.total - task.completed) / rate))
        return Text(f"ETA {left // 3600}:{left // 60 % 60:02d}:{left % 60:02d}")


def _summary(rows: list[dict], report: Path) -> None:
    failed = sum(r["status"] != "ok" for r in rows)
    console.print(f"{len(rows)} runs, {failed} not ok; report: {report}")


@app.command()
def view(folder: Path = typer.Argument(..., help="A run folder holding recording.rrd, or an "
                                                 ".rrd file."),
         web: bool = typer.Option(False, help="Serve the web viewer on a local port instead "
                                              "of opening the native one."),
         port: int = typer.Option(9090, min=1, max=65535, help="The web viewer's port.")):
    """Open a run's Rerun recording (written with --rerun save) in the Rerun viewer."""
    command = viewer_command(folder, web, port)
    raise typer.Exit(subprocess.run(command).returncode)


def viewer_command(folder: Path, web: bool, port: int) -> list[str]:
    """The rerun command line that shows ``folder``'s recording; BadParameter if there is
    none (a run writes one with --rerun save)."""
    rrd = folder if folder.suffix == ".rrd" else folder / "recording.rrd"
    if not rrd.is_file():
        raise typer.BadParameter(f"expected a run folder holding recording.rrd or an .rrd file, "
                                 f"got {folder} (no {rrd}); run with --rerun save to write "
                                 f"one", param_hint="FOLDER")
    rerun = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    if rerun is None:
        raise typer.BadParameter("the rerun viewer is not installed: pip install rerun-sdk "
                                 "puts `rerun` beside python", param_hint="FOLDER")
    web_args = ["--web-viewer", "--web-viewer-port", str(port)] if web else []
    return [rerun, str(rrd), *web_args]


@app.command()
def report(folder: Path = typer.Argument(..., help="A sweep output folder.")):
    """Re-render report.md, table1.csv and the figures of a sweep folder."""
    from .batch import rebuild_table
    from .registration.report import write_report
    from .registration.sweep import COLUMNS

    try:
        if (folder / "sweep.csv").exists():         # every run folder present, also unlisted
            rebuild_table(folder, "sweep.csv", COLUMNS)
        console.print(f"wrote {write_report(folder)}")
    except FileNotFoundError as exc:
        raise typer.BadParameter(str(exc), param_hint="FOLDER") from None


@app.command()
def demo(out: Path = typer.Option(Path("runs/demo"), help="Output folder for result.json."),
         seed: int = typer.Option(0, help="Seed of the one random generator."),
         eye: str = typer.Option(",".join(EYES), help="Eyes to run, comma-separated.")):
    """Seed-000 registration on analytic clouds: radii before/after CC, MFME, Chamfer, true TRE."""
    from .registration.demo import run_demo

    eyes = list(_choices(eye, EYES, "--eye"))
    with console.status("registering") as status:
        rows = run_demo(eyes, seed, progress=lambda msg: status.update(msg))
    path = write_result(out, {"seed": seed, "eyes": rows, "versions": versions()})
    console.print(_demo_table(rows))
    console.print(f"wrote {path}")


_DEMO_ROWS = [("R iiOCT (mm)", "radius_iioct_mm", "{:.3f}", 0),
              ("R OCT before CC (mm)", "radius_oct_before_cc_mm", "{:.2f}", 1),
              ("R OCT after CC (mm)", "radius_oct_after_cc_mm", "{:.3f}", 2),
              ("MFME without CC (µm)", "mfme_um_without_cc", "{:.0f}", None),
              ("MFME with CC (µm)", "mfme_um_with_cc", "{:.0f}", None),
              ("CD without CC (µm)", "cd_um_without_cc", "{:.0f}", None),
              ("CD with CC (µm)", "cd_um_with_cc", "{:.1f}", None),
              ("true TRE without CC (µm)", "tre_um_without_cc", "{:.0f}", None),
              ("true TRE with CC (µm)", "tre_um_with_cc", "{:.0f}", None)]


def _demo_table(rows: list[dict]) -> Table:
    """Figures down, eyes across, each beside seed 000's value where the paper has one."""
    from .registration.report import reference_radii

    radii = reference_radii()
    table = Table(title="seed-000 pipeline on analytic clouds")
    table.add_column("figure")
    for row in rows:
        table.add_column(row["eye"], justify="right")
        table.add_column("seed 000", justify="right", style="dim")
    for label, key, fmt, ref in _DEMO_ROWS:
        cells = []
        for row in rows:
            paper = radii.get(row["eye"])
            cells += [fmt.format(row[key]), "" if ref is None or paper is None else str(paper[ref])]
        table.add_row(label, *cells)
    return table


def main() -> None:
    """Console entry point: library errors become a message and exit code 2 (usage errors get
    theirs from the parser)."""
    try:
        app()
    except RUN_ERRORS as exc:
        err_console.print(f"[bold red]error:[/] {escape(str(exc))}")
        sys.exit(2)
