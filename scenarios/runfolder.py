"""One run into its own folder of a batch, whole or not at all, and the records that folders
hold (what ``--resume`` reads).

A run is staged in ``out/.partial/<name>/`` (the executor's files, then ``result.json``) and
renamed to ``out/<name>`` when it has finished; a run folder it replaces is renamed aside to
``out/.replaced/<name>/`` first and removed after. A process killed at any point leaves either
the earlier folder or the new one under ``out/<name>`` (``recover`` finishes or undoes a swap
cut short and removes stale staging), never a half-written one. A run that fails gets a failure
record (one file, written atomically) and keeps what its folder held before.

Every record says which run it is: the resolved scenario (as JSON), its seed and the library
versions, beside the figures or the error, the status and the run's table row.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from octreg import OctregError
from sim.errors import SimError

from .errors import ConfigurationError, ScenarioError
from .io import versions, write_result
from .record import make_recorder

RUN_ERRORS = (OctregError, SimError, ScenarioError)
STAGING, ASIDE = ".partial", ".replaced"           # hidden folders of a batch's out


def run_staged(planned, out: Path, execute, rerun: str = "off") -> dict:
    """Run ``planned`` (a ``batch.Planned``) into out/<name>/ through a staging folder; its
    table row. A run error becomes a failure record; other exceptions propagate and leave the
    folder as it was."""
    out, folder = Path(out), Path(out) / planned.name
    stage = _stage(folder)
    shutil.rmtree(stage, ignore_errors=True)        # a dead attempt's (Ray retries a run)
    stage.mkdir(parents=True)
    row, done = execute_into(planned, stage, folder, execute, rerun,
                             cleanup=lambda: shutil.rmtree(stage, ignore_errors=True))
    if done:
        commit(stage, folder)
    return row


def execute_into(planned, where: Path, folder: Path, execute, rerun: str,
                 cleanup=lambda: None) -> tuple[dict, bool]:
    """Execute ``planned`` with its files written into ``where`` (its run folder, or the
    folder's stage): (its table row, True) once ``result.json`` is in ``where``. A run error
    becomes a failure record in ``folder`` (row, False); other exceptions propagate. Either
    way the recording is discarded and ``cleanup()`` runs; a finished run without a recording
    drops an earlier one."""
    recorder = make_recorder(rerun, planned.name, where / "recording.rrd")
    try:
        outcome = execute(planned.scenario, where, recorder)
    except RUN_ERRORS as exc:
        recorder.discard()
        cleanup()
        return write_failed(folder, planned, str(exc)), False
    except BaseException:
        recorder.discard()
        cleanup()
        raise
    recorder.close()
    row = result_row(planned, outcome)
    write_result(where, identity(planned.scenario) | outcome.figures, outcome.status, row)
    if rerun != "save":
        (where / "recording.rrd").unlink(missing_ok=True)
    return row, True


def result_row(planned, outcome) -> dict:
    """The table row of a finished run: labels, status, scalar figures, stage timings, cells;
    a label wins over a figure of its name (the leaderboard's method "icp_nocc" is the
    pipeline's "icp")."""
    return planned.labels | cells(outcome.figures) | outcome.cells | planned.labels \
        | {"status": outcome.status}


def cells(figures: dict) -> dict:
    """The scalar figures of a result and its stage timings as t_<stage>_s."""
    row = {k: v for k, v in figures.items() if isinstance(v, (int, float, str, bool))}
    row.update({f"t_{k}_s": v for k, v in figures.get("timings_s", {}).items()})
    return row


def identity(scn) -> dict:
    """What a record says of its run: the resolved scenario (JSON), its seed, the versions."""
    return {"scenario": scn.model_dump(mode="json"), "seed": scn.seed, "versions": versions()}


def write_failed(folder: Path, planned, error: str, lost: bool = False) -> dict:
    """A failure record in ``folder`` (created whole if absent; an existing folder keeps its
    earlier files, listed in the record); ``lost``: the run's worker died, so ``--resume``
    runs it again. Returns the record's row."""
    folder = Path(folder)
    stage = _stage(folder)
    shutil.rmtree(stage, ignore_errors=True)        # what a dead worker left
    row = planned.labels | {"status": f"failed: {error}"}
    kept = sorted(p.name for p in folder.iterdir() if p.name != "result.json") \
        if folder.is_dir() else []
    record = identity(planned.scenario) | {"error": error, "lost": lost,
                                           "files_from_earlier_run": kept}
    if folder.is_dir():
        write_result(folder, record, "failed", row)
        return row
    stage.mkdir(parents=True)
    write_result(stage, record, "failed", row)
    commit(stage, folder)
    return row


def commit(stage: Path, folder: Path) -> None:
    """Rename the finished ``stage`` to ``folder``, replacing an earlier folder whole."""
    if not folder.exists():
        os.rename(stage, folder)
        return
    aside = folder.parent / ASIDE / folder.name
    shutil.rmtree(aside, ignore_errors=True)
    aside.parent.mkdir(exist_ok=True)
    os.rename(folder, aside)
    os.rename(stage, folder)
    shutil.rmtree(aside)


def recover(out: Path) -> None:
    """Finish or undo every swap in ``out`` that a killed process cut short and remove stale
    staging (run only while no batch writes into ``out``)."""
    out = Path(out)
    for aside in sorted((out / ASIDE).glob("*")):
        folder = out / aside.name
        stage = _stage(folder)
        if not folder.exists():
            finished = (stage / "result.json").exists()
            os.rename(stage if finished else aside, folder)
        shutil.rmtree(aside, ignore_errors=True)
    for hidden in (STAGING, ASIDE):
        shutil.rmtree(out / hidden, ignore_errors=True)
    for tmp in out.glob(".*.tmp"):                  # io.atomic_write's, cut short
        tmp.unlink(missing_ok=True)


def tidy(out: Path) -> None:
    """Remove the batch's hidden folders from ``out`` once they are empty."""
    for hidden in (STAGING, ASIDE):
        try:
            (Path(out) / hidden).rmdir()
        except OSError:                             # absent, or a run of another batch
            pass


def _stage(folder: Path) -> Path:
    """Where a run is written until it has finished (named as its folder: executors may use
    the name)."""
    return folder.parent / STAGING / folder.name


def read_record(folder: Path) -> dict | None:
    """The record ``folder`` holds (result.json), None if it holds none; ConfigurationError
    for a file that is not one (edited by hand: the engine writes records whole)."""
    path = Path(folder) / "result.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigurationError(f"{path}: expected a run record (JSON), got {exc}; move the "
                                 "folder away or choose another --out") from None


def same_run(record: dict, scn) -> bool:
    """Whether ``record`` is a record of ``scn``: the same resolved scenario and seed."""
    return record.get("seed") == scn.seed and _canonical(record.get("scenario")) == \
        _canonical(scn.model_dump(mode="json"))


def _canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True)
