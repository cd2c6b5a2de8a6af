"""The ``eyesim`` command line. Errors become one message and exit code 2, never a traceback."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from octreg import OctregError
from sim.errors import SimError

from .io import versions, write_json

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="eyesim: simulation testbed for robot-assisted vitreoretinal surgery.")
console = Console()
err_console = Console(stderr=True)

EYES = ("model_eye", "porcine")


@app.callback()
def _root() -> None:
    """eyesim: simulation testbed for robot-assisted vitreoretinal surgery."""


def _parse_eyes(text: str) -> list[str]:
    eyes = [e.strip() for e in text.split(",") if e.strip()]
    bad = [e for e in eyes if e not in EYES]
    if bad or not eyes:
        raise typer.BadParameter(f"expected a comma-separated list of {', '.join(EYES)}; "
                                 f"got {text!r}", param_hint="--eye")
    return eyes


@app.command()
def demo(out: Path = typer.Option(Path("runs/demo"), help="Output folder for result.json."),
         seed: int = typer.Option(0, help="Seed of the one random generator."),
         eye: str = typer.Option(",".join(EYES), help="Eyes to run, comma-separated.")):
    """Seed-000 registration on analytic clouds: radii before/after CC, MFME, Chamfer, true TRE."""
    from .demo import run_demo

    eyes = _parse_eyes(eye)
    with console.status("registering") as status:
        rows = run_demo(eyes, seed, progress=lambda msg: status.update(msg))
    path = write_json(out / "result.json", {"seed": seed, "eyes": rows, "versions": versions()})
    console.print(_demo_table(rows))
    console.print(f"wrote {path}")


# seed 000, Results: radii by iiOCT, OCT before and after CC [mm]
_SEED000_RADII = {"model_eye": (9.356, 20.6, 9.373), "porcine": (10.706, 28.8, 11.166)}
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
    table = Table(title="seed-000 pipeline on analytic clouds")
    table.add_column("figure")
    for row in rows:
        table.add_column(row["eye"], justify="right")
        table.add_column("seed 000", justify="right", style="dim")
    for label, key, fmt, ref in _DEMO_ROWS:
        cells = []
        for row in rows:
            paper = _SEED000_RADII.get(row["eye"])
            cells += [fmt.format(row[key]), "" if ref is None or paper is None else str(paper[ref])]
        table.add_row(label, *cells)
    return table


def main() -> None:
    """Console entry point: library errors become a message and exit code 2 (usage errors get
    theirs from the parser)."""
    try:
        app()
    except (OctregError, SimError) as exc:
        err_console.print(f"[bold red]error:[/] {exc}")
        sys.exit(2)
