"""What the ``eyesim`` commands share: the Typer app, the consoles, the batch engine's options,
choice parsing, scenario loading with overrides, and one progress bar over a batch's runs."""

from __future__ import annotations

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
from rich.text import Text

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
OVERWRITE = typer.Option(False, help="Replace the results of run folders that already hold "
                                     "some.")
SETS = typer.Option([], "--set", help="KEY=VALUE for every run (repeatable).")


def seeds_option(default: str):
    """The --seeds option of a batch command, defaulting to ``default``."""
    return typer.Option(default, help="N (seeds 0..N-1) or a list 0,1,2.")


@app.callback()
def _root() -> None:
    """eyesim: simulation testbed for robot-assisted vitreoretinal surgery."""


def choices(text: str, valid: tuple[str, ...], option: str) -> tuple[str, ...]:
    """A comma-separated option checked against its valid values."""
    items = tuple(v.strip() for v in text.split(",") if v.strip())
    bad = [v for v in items if v not in valid]
    if bad or not items:
        raise typer.BadParameter(f"expected a comma-separated list of {', '.join(valid)}; "
                                 f"got {text!r}", param_hint=option)
    return items


def rerun_mode(mode: str) -> str:
    if mode not in RERUN_MODES:
        raise typer.BadParameter(f"expected one of {', '.join(RERUN_MODES)}; got {mode!r}",
                                 param_hint="--rerun")
    return mode

def scenario_of(file: Path, seed: int | None, sets: list[str]):
    """The scenario of ``file`` with ``--seed`` and every ``--set`` applied and validated."""
    from .overrides import apply_sets, with_value
    from .schema import load

    scn = load(file)
    if seed is not None:
        scn = with_value(scn, "seed", seed)
    return apply_sets(scn, sets)


def backend_of(name: str, workers: int | None, address: str | None):
    """The batch backend of --backend, --workers and --address (checked before any work)."""
    from .choose import make_backend

    return make_backend(name, workers, address)


def sweep_filter(trajectory: str, spacing: str, eye: str, cc: str):
    from .registration.sweep import SweepFilter

    return SweepFilter(
        choices(trajectory, ("T1", "T2"), "--trajectory"),
        choices(spacing, ("S1", "S2", "S3"), "--spacing"),
        choices(eye, EYES, "--eye"),
        tuple(v == "on" for v in choices(cc, ("off", "on"), "--cc")))

def with_progress(label: str, total: int, work):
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


def run_batch(label: str, runs: list, run, report, engine) -> None:
    """``run(runs, progress=..., backend=engine)`` under one bar, then ``report(rows)`` (the
    report's path) and the one-line summary."""
    rows = with_progress(label, len(runs),
                         lambda progress: run(runs, progress=progress, backend=engine))
    summary(rows, report(rows))


def summary(rows: list[dict], report: Path) -> None:
    failed = sum(r["status"] != "ok" for r in rows)
    console.print(f"{len(rows)} runs, {failed} not ok; report: {report}")
