"""The batch executor of targeting runs: run, then report.md and targets.png beside the
result."""

from __future__ import annotations

from pathlib import Path

from ..batch import Executor, Outcome
from ..registration.acquire import Acquirer
from ..registration.runner import status
from .report import save_report
from .runner import run_targeting


def executor(acquirer: Acquirer | None = None, progress=lambda msg: None,
             keep: list | None = None) -> Executor:
    """An executor sharing one Acquirer over its runs; ``keep`` collects the outputs."""
    acquirer = acquirer or Acquirer()

    def execute(scn, folder: Path, recorder) -> Outcome:
        output = run_targeting(scn, acquirer, recorder, progress=progress)
        save_report(folder, output)
        if keep is not None:
            keep.append(output)
        return Outcome(output.figures, status(output.figures))

    return execute
