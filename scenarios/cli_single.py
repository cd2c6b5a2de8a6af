"""The ``eyesim`` commands of one scenario or run: validate, run, calibrate, view, demo."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import typer
from rich.markup import escape
from rich.table import Table

from .cli_common import EYES, app, choices, console, err_console, rerun_mode, scenario_of
from .errors import ConfigurationError, ScenarioError
from .io import versions, write_result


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
def run_cmd(file: Path = typer.Argument(..., help="A scenario TOML file (registration, "
                                                    "calibration or targeting)."),
            out: Path = typer.Option(None, help="Output folder (default runs/<file stem>)."),
            seed: int = typer.Option(None, help="Override the scenario's seed."),
            set_: list[str] = typer.Option([], "--set", help="KEY=VALUE override "
                                                            "(repeatable)."),
            rerun: str = typer.Option("off", help="Rerun recording: save, spawn or off."),
            overwrite: bool = typer.Option(False, help="Replace the results a folder holds.")):
    """Run one scenario; write result.json (and recording.rrd): a registration (seed 000); for
    kind = "calibration", a calibration and targeting run (seed 001) with its report; for
    kind = "targeting", a registration whose sites, picked in the OCT, the robot then reaches."""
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

    mode = rerun_mode(rerun)
    scn = scenario_of(file, seed, sets)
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


def _executor(scn, status, kept: list):
    if scn.kind == "calibration":
        from .calibration.execute import executor

        return executor(lambda msg: status.update(f"{scn.name}: {msg}"), keep=kept)
    if scn.kind == "targeting":
        from .targeting.execute import executor

        return executor(progress=lambda msg: status.update(f"{scn.name}: {msg}"), keep=kept)
    from .registration.execute import executor

    return executor(picture=True, keep=kept)


def _print_run(scn, output, out: Path) -> None:
    if scn.kind == "calibration":
        from .calibration.runner import summary_markdown

        console.print(summary_markdown(output.figures))
        console.print(f"report: {out / 'report.md'}")
    elif scn.kind == "targeting":
        console.print(_targeting_table(output.figures))
        console.print(f"report: {out / 'report.md'}, picture: {out / 'targets.png'}")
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


def _targeting_table(f: dict) -> Table:
    t = Table(title=f"{f['scenario']['name']}: targeting error {f['targeting_error_um']:.1f} µm"
                    f" (true TRE {f['tre_um']:.1f} µm)")
    for c in ("site", "3-D (µm)", "lateral (µm)", "axial (µm)", "least margin (µm)",
              "touched"):
        t.add_column(c, justify="left" if c == "site" else "right")
    for r in f["sites"]:
        t.add_row(r["name"], f"{r['error_um']:.1f}", f"{r['lateral_um']:.1f}",
                  f"{r['axial_um']:+.1f}", f"{r['min_margin_um']:.0f}",
                  ", ".join(r["touched_parts"]) or "no")
    return t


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
def demo(out: Path = typer.Option(Path("runs/demo"), help="Output folder for result.json."),
         seed: int = typer.Option(0, help="Seed of the one random generator."),
         eye: str = typer.Option(",".join(EYES), help="Eyes to run, comma-separated.")):
    """Seed-000 registration on analytic clouds: radii before/after CC, MFME, Chamfer, true TRE."""
    from .registration.demo import run_demo

    eyes = list(choices(eye, EYES, "--eye"))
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
