"""The batch executor of calibration runs: run seed 001's procedure, then its report, tables
and pictures beside the result."""

from __future__ import annotations

from pathlib import Path

from ..batch import Executor, Outcome
from .report import save_run
from .runner import run_calibration


def executor(progress=lambda msg: None, keep: list | None = None) -> Executor:
    """``progress(msg)`` is told each volume and target; ``keep`` collects the outputs."""

    def execute(scn, folder: Path, recorder) -> Outcome:
        output = run_calibration(scn, recorder, progress=progress)
        save_run(folder, output)
        if keep is not None:
            keep.append(output)
        return Outcome(output.figures)

    return execute
