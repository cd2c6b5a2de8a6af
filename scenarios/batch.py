"""The batch engine: a plan (named scenarios with the labels of their table row) -> run each
-> one writer per run folder -> one table. Table 1 sweeps, studies and Fig. 8 are plans with
reports on their tables; ``eyesim run`` is a plan of one.

A run folder gets the executor's own files first and ``result.json`` last, whole or not at
all (``io.write_result``), with the run's table row in it; a run that fails gets a failure
record instead and the batch goes on. The table is rebuilt from every run folder present and
rewritten atomically after every run, so an interrupted batch keeps what it finished and a
later batch into the same folder keeps the earlier rows.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from octreg import OctregError
from sim.errors import SimError

from .errors import ConfigurationError, ScenarioError
from .io import check_writable, write_csv, write_failure, write_result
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
             on_row: Callable[[dict, int], None] = lambda row, i: None,
             overwrite: bool = False) -> list[dict]:
    """Run every planned run into out/<name>/; out/<table> holds the row of every run folder
    present (this plan's first, in its order); returns those rows. Refuses, before any work,
    an unwritable ``out`` and run folders that already hold results (unless ``overwrite``)."""
    out = Path(out)
    check_writable(out)
    check_unused([out / p.name for p in plan], overwrite)
    rows = table_rows(out)                         # earlier runs' rows, read once
    order = [p.name for p in plan] + sorted(set(rows) - {p.name for p in plan})
    for i, planned in enumerate(plan):
        progress(i, planned.name)
        rows[planned.name] = run_one(planned, out / planned.name, execute, rerun)
        write_csv(out / table, [rows[n] for n in order if n in rows], columns)
        on_row(rows[planned.name], i)
    return [rows[n] for n in order if n in rows]


def check_unused(folders: list[Path], overwrite: bool) -> None:
    """ConfigurationError when a run folder already holds a result and ``overwrite`` is off."""
    used = [str(f) for f in folders if (Path(f) / "result.json").exists()]
    if used and not overwrite:
        shown = ", ".join(used[:3]) + (f" and {len(used) - 3} more" if len(used) > 3 else "")
        raise ConfigurationError(f"expected new run folders, but {len(used)} already hold "
                                 f"results ({shown}); pass --overwrite to replace them or "
                                 "choose another --out")


def table_rows(out: Path) -> dict[str, dict]:
    """Run folder name -> the table row its result.json holds, for every run folder of
    ``out``."""
    rows = {}
    for path in sorted(Path(out).glob("*/result.json")):
        rows[path.parent.name] = json.loads(path.read_text()).get("row") or {
            "run": path.parent.name}
    return rows


def run_one(planned: Planned, folder: Path, execute: Executor, rerun: str = "off") -> dict:
    """One run into ``folder``: its table row (labels, status, figures). A run error becomes
    a failure record, other exceptions propagate; a failed run's recording is discarded and
    nothing the folder held before is removed. A finished run without a recording removes
    the folder's earlier one (it would be out of step with the new result)."""
    folder = Path(folder)
    recorder = make_recorder(rerun, planned.name, folder / "recording.rrd")
    try:
        outcome = execute(planned.scenario, folder, recorder)
    except RUN_ERRORS as exc:
        recorder.discard()
        return write_failure(folder, planned.scenario, exc, planned.labels)
    except BaseException:
        recorder.discard()
        raise
    recorder.close()
    row = planned.labels | {"status": outcome.status} | cells(outcome.figures) | outcome.cells
    write_result(folder, outcome.figures, outcome.status, row)
    if rerun != "save":
        (folder / "recording.rrd").unlink(missing_ok=True)
    return row


def cells(figures: dict) -> dict:
    """The scalar figures of a result and its stage timings as t_<stage>_s."""
    row = {k: v for k, v in figures.items() if isinstance(v, (int, float, str, bool))}
    row.update({f"t_{k}_s": v for k, v in figures.get("timings_s", {}).items()})
    return row
