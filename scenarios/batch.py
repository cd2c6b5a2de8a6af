"""The batch engine: a plan (named scenarios with the labels of their table row) -> run each on
a backend (``scenarios.backends``: this process, a local pool or Ray) -> one folder per run ->
one table. Table 1 sweeps, studies and Fig. 8 are plans with reports on their tables;
``eyesim run`` is a plan of one.

A sweep folder is its own record. Each run's folder is written whole or not at all
(``scenarios.runfolder``: staged, then renamed into place) with ``result.json`` inside: the
resolved scenario, seed, versions, figures or failure, status and the run's table row. A run
that fails gets a failure record and the batch goes on. The table is rebuilt from every run
folder present and rewritten atomically after every run, so an interrupted batch keeps what
it finished, a later batch into the same folder keeps the earlier rows, and ``resume`` skips
the runs whose folders already hold a record of the same scenario and seed.
"""

from __future__ import annotations

import csv
from collections import Counter
from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ConfigurationError
from .io import check_writable, write_csv
from .runfolder import (
    execute_into,
    read_record,
    recover,
    same_run,
    tidy,
)

__all__ = ["Executor", "Outcome", "Planned", "check_unused", "rebuild_table", "run_one",
           "run_plan", "table_rows"]


@dataclass(frozen=True)
class Planned:
    """One run of a plan: its folder name, the validated scenario, its row labels, and
    ``share``: a hashable key equal for runs that share expensive products (a backend runs
    them in one worker, in plan order; None: nothing shared)."""

    name: str
    scenario: object
    labels: dict = field(default_factory=dict)
    share: Hashable | None = None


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
             progress: Callable[[int, str], None] = lambda done, name: None,
             on_row: Callable[[dict, int], None] = lambda row, i: None,
             overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    """Run every planned run into out/<name>/ on ``backend`` (default ``backends.Serial()``;
    a worker backend needs a picklable ``execute``, e.g. ``backends.Made``); out/<table> holds
    the row of every run folder present (this plan's first, in its order); returns those rows.

    Refuses, before any work, an unwritable ``out`` and run folders that already hold records,
    unless ``overwrite`` (run them again) or ``resume`` (skip those of the same scenario and
    seed, but run again those whose worker died). ``progress(done, "")`` is called once before
    the work (done: the runs skipped) and ``progress(done, name)`` after each run finishes;
    ``on_row(row, plan index)`` with each finished run's row, in the order they finish."""
    from .backends import Serial

    out = Path(out)
    check_writable(out)
    recover(out)
    todo = select(plan, out, overwrite, resume)
    rows = table_rows(out)                         # earlier runs' rows, read once
    order = [p.name for p in plan] + sorted(set(rows) - {p.name for p in plan})
    write_csv(out / table, [rows[n] for n in order if n in rows], columns)
    done = len(plan) - len(todo)
    progress(done, "")
    for i, row in (backend or Serial()).run([(i, plan[i]) for i in todo], execute, out, rerun):
        rows[plan[i].name] = row
        write_csv(out / table, [rows[n] for n in order if n in rows], columns)
        on_row(row, i)
        done += 1
        progress(done, plan[i].name)
    tidy(out)
    return [rows[n] for n in order if n in rows]


def select(plan: list[Planned], out: Path, overwrite: bool, resume: bool) -> list[int]:
    """Indexes of the planned runs to do (see ``run_plan``); ConfigurationError on repeated
    run names or on used folders that neither flag admits."""
    repeated = [n for n, k in Counter(p.name for p in plan).items() if k > 1]
    if repeated:
        raise ConfigurationError(f"expected one run per folder name, got {len(repeated)} "
                                 f"names planned twice: {', '.join(repeated[:3])}")
    todo, used = [], []
    for i, planned in enumerate(plan):
        record = read_record(out / planned.name)
        if record is None:
            todo.append(i)
        elif resume and same_run(record, planned.scenario):
            if record.get("lost"):
                todo.append(i)
        elif overwrite:
            todo.append(i)
        else:
            used.append(str(out / planned.name))
    if used:
        raise ConfigurationError(_used_message(used, resume))
    return todo


def _used_message(used: list[str], resume: bool) -> str:
    shown = ", ".join(used[:3]) + (f" and {len(used) - 3} more" if len(used) > 3 else "")
    if resume:
        return (f"--resume: expected run folders holding records of the same scenario and "
                f"seed, but {len(used)} hold records of another ({shown}); pass --overwrite "
                "to replace them or choose another --out")
    return (f"expected new run folders, but {len(used)} already hold results ({shown}); pass "
            "--resume to keep those of the same scenario and seed, --overwrite to replace "
            "them, or choose another --out")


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
        if not path.parent.name.startswith("."):       # staging (runfolder)
            record = read_record(path.parent)
            rows[path.parent.name] = record.get("row") or {"run": path.parent.name}
    return rows


def rebuild_table(out: Path, table: str, columns=None) -> Path:
    """out/<table> rewritten from every run folder present (the runs it lists first, in its
    order, then the others): after a driver was killed between a run and the table."""
    out = Path(out)
    rows = table_rows(out)
    listed = []
    if (out / table).exists():
        with open(out / table, newline="") as fh:
            listed = [r.get("run") for r in csv.DictReader(fh)]
    order = [n for n in listed if n in rows] + sorted(set(rows) - set(listed))
    return write_csv(out / table, [rows[n] for n in order], columns)


def run_one(planned: Planned, folder: Path, execute: Executor, rerun: str = "off") -> dict:
    """One run into ``folder`` itself (``eyesim run``: the folder is the user's, nothing in it
    is replaced but the run's own files): its table row (labels, status, figures). A run error
    becomes a failure record, other exceptions propagate; a failed run's recording is
    discarded and nothing the folder held before is removed. A finished run without a
    recording removes the folder's earlier one (it would be out of step with the new
    result)."""
    folder = Path(folder)
    return execute_into(planned, folder, folder, execute, rerun)[0]
