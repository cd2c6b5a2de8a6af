"""The batch engine: a plan (named scenarios with the labels of their table row) -> run each
-> one writer per run folder -> one table. Table 1 sweeps, studies and Fig. 8 are plans with
reports on their tables; ``eyesim run`` is a plan of one.

A run folder gets the executor's own files first and ``result.json`` last, whole or not at
all (``io.write_result``); a run that fails gets a failure record instead and the batch goes
on. The table is rewritten atomically after every run, so an interrupted batch keeps what it
finished.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from octreg import OctregError
from sim.errors import SimError

from .errors import ScenarioError
from .io import write_csv, write_failure, write_result
from .record import make_recorder

RUN_ERRORS = (OctregError, SimError, ScenarioError)


@dataclass(frozen=True)
class Planned:
    """One run of a plan: its folder name, the validated scenario, its row labels."""

    name: str
    scenario: object
    labels: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Outcome:
    """What an executor returns: the result.json figures, the run's status ("ok" or what
    went wrong that still left figures), and extra row cells."""

    figures: dict
    status: str = "ok"
    cells: dict = field(default_factory=dict)


Executor = Callable[[object, Path, object], Outcome]    # (scenario, folder, recorder)


def run_plan(plan: list[Planned], out: Path, execute: Executor, table: str,
             columns=None, rerun: str = "off",
             progress: Callable[[int, str], None] = lambda i, name: None,
             on_row: Callable[[dict, int], None] = lambda row, i: None) -> list[dict]:
    """Run every planned run into out/<name>/; rows to out/<table>; returns the rows."""
    out, rows = Path(out), []
    for i, planned in enumerate(plan):
        progress(i, planned.name)
        rows.append(planned.labels | run_one(planned, out / planned.name, execute, rerun))
        write_csv(out / table, rows, columns)
        on_row(rows[-1], i)
    return rows


def run_one(planned: Planned, folder: Path, execute: Executor, rerun: str = "off") -> dict:
    """One run into ``folder``: its row cells (status, figures). A run error becomes a
    failure record, other exceptions propagate; a failed run's recording is discarded."""
    recorder = make_recorder(rerun, planned.name, Path(folder) / "recording.rrd")
    try:
        outcome = execute(planned.scenario, Path(folder), recorder)
    except RUN_ERRORS as exc:
        recorder.discard()
        return write_failure(folder, planned.scenario, exc)
    except BaseException:
        recorder.discard()
        raise
    recorder.close()
    write_result(folder, outcome.figures, outcome.status)
    return {"status": outcome.status} | cells(outcome.figures) | outcome.cells


def cells(figures: dict) -> dict:
    """The scalar figures of a result and its stage timings as t_<stage>_s."""
    row = {k: v for k, v in figures.items() if isinstance(v, (int, float, str, bool))}
    row.update({f"t_{k}_s": v for k, v in figures.get("timings_s", {}).items()})
    return row
