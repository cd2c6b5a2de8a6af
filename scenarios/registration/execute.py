"""The batch executor of registration runs: run, then the run folder's files beside its
result (distances for Fig. 7, the fovea slice for Fig. 8, optionally registration.png)."""

from __future__ import annotations

from pathlib import Path

from ..batch import Executor, Outcome
from ..io import write_npz
from .acquire import Acquirer
from .figure import fovea_slice, registration_png
from .runner import RunOutput, run, status


def executor(acquirer: Acquirer | None = None, picture: bool = False,
             keep: list | None = None) -> Executor:
    """An executor sharing one Acquirer over its runs (each scene, OCT volume and dense scan
    is made once); ``picture`` also writes registration.png; ``keep`` collects RunOutputs."""
    acquirer = acquirer or Acquirer()

    def execute(scn, folder: Path, recorder) -> Outcome:
        output = run(scn, acquirer, recorder)
        _files(output, folder, picture)
        if keep is not None:
            keep.append(output)
        return Outcome(output.figures, status(output.figures), _cells(output.figures))

    return execute


def _files(output: RunOutput, folder: Path, picture: bool) -> None:
    write_npz(folder / "distances.npz", distances=output.distances, in_crop=output.in_crop)
    fovea = output.result.landmarks_registered.fovea
    write_npz(folder / "slice.npz", **fovea_slice(output.result.registered,
                                                   output.target_points, fovea))
    if picture:
        registration_png(output, folder / "registration.png")


NOT_THE_METHOD = ("simulation", "metrics", "evaluation")     # stages every method shares


def _cells(f: dict) -> dict:
    """Fig. 8's cells: the displacement jump (CPD) and the registration stage's time; the
    leaderboard's: the time of every stage of the method (sphere fits, CC, alignment and
    ICP/CPD, or the plugin call)."""
    t = f["timings_s"]
    return {"jump_um_p99": (f.get("cpd") or {}).get("jump_um_p99", float("nan")),
            "t_register_s": t.get("cpd", t.get("icp", float("nan"))),
            "t_method_s": sum(v for k, v in t.items() if k not in NOT_THE_METHOD)}
