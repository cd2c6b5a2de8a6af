"""Sweeps: many registration runs, one row each in ``sweep.csv``, every run's files in its own
folder. The default is seed 000's Table 1: T1/T2 x S1–S3 x CC off/on x both eyes (24 runs).

With Rerun on, every run writes its own ``recording.rrd`` and ``sweep.rrd`` holds the metrics
as scalars over the runs. Runs share one ``Acquirer``, so each scene, OCT volume and dense
iiOCT scan is made once. A run whose registration fails is a row with its error, not the end
of the sweep. The table is rewritten (atomically) after every run, so an interrupted sweep
keeps what it finished.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from octreg import OctregError

from .acquire import Acquirer
from ..io import write_csv, write_failure, write_json, write_npz
from ..record import make_recorder
from .runner import run
from ..schema import load
from .schema import Scenario
from ..shipped import REGISTRATION_FILES

COLUMNS = ("run", "eye", "trajectory", "spacing", "cc", "status", "mfme_um", "cd_um", "tre_um",
           "cd_um_trajectory", "crop_radius_mm", "evaluation_reference", "radius_iioct_mm",
           "radius_oct_before_cc_mm", "radius_oct_after_cc_mm", "n_iioct_points",
           "acquisition_time_s", "t_simulation_s", "t_sphere_fit_s", "t_curvature_correction_s",
           "t_initial_alignment_s", "t_icp_s", "t_metrics_s", "t_evaluation_s")


@dataclass(frozen=True)
class SweepFilter:
    """Which runs: values allowed per axis (None: all)."""

    trajectories: tuple[str, ...] = ("T1", "T2")
    spacings: tuple[str, ...] = ("S1", "S2", "S3")
    eyes: tuple[str, ...] = ("model_eye", "porcine")
    cc: tuple[bool, ...] = (False, True)


def shipped(flt: SweepFilter, seed: int | None = None,
            directory: Path = REGISTRATION_FILES) -> list[tuple[str, Scenario]]:
    """(file stem, scenario) for every shipped scenario file whose eye, trajectory and spacing
    the filter admits; ``seed`` overrides the files' seeds."""
    out = []
    for path in sorted(Path(directory).glob("*.toml")):
        scn = load(path)
        t = scn.trajectory
        if scn.eye.preset in flt.eyes and t.name in flt.trajectories \
                and t.spacing in flt.spacings:
            out.append((path.stem, scn if seed is None else
                        scn.model_copy(update={"seed": seed})))
    return out


def plan_runs(flt: SweepFilter, seed: int | None = None,
              directory: Path = REGISTRATION_FILES) -> list[tuple[str, Scenario]]:
    """(run name, scenario) for every shipped scenario file and CC value the filter admits."""
    runs = []
    for stem, scn in shipped(flt, seed, directory):
        for cc in flt.cc:
            pipe = scn.pipeline.model_copy(update={"curvature_correction": cc})
            runs.append((f"{stem}_{'cc' if cc else 'nocc'}",
                         scn.model_copy(update={"pipeline": pipe})))
    return runs


def sweep(runs: list[tuple[str, Scenario]], out: Path, rerun: str = "off",
          progress: Callable[[int, str], None] = lambda i, name: None) -> list[dict]:
    """Run every (name, scenario); write out/<name>/{result.json, distances.npz} and
    out/sweep.csv; returns the rows. ``progress(done, name)`` is called before each run."""
    out = Path(out)
    acquirer, rows = Acquirer(), []
    overview = make_recorder("save" if rerun != "off" else "off", "sweep", out / "sweep.rrd")
    for i, (name, scn) in enumerate(runs):
        progress(i, name)
        rows.append(_one(name, scn, out / name, acquirer, rerun))
        write_table(out / "sweep.csv", rows)
        _log_overview(overview, rows[-1], i)
    overview.close()
    return rows


def _log_overview(rec, row: dict, step: int) -> None:
    """The sweep's metrics as scalars over the runs (one series per eye and CC setting)."""
    tag = f"{row['eye']}/{'cc' if row['cc'] else 'nocc'}"
    for key in ("cd_um", "mfme_um", "tre_um"):
        if key in row:
            rec.scalar(f"/metrics/{tag}/{key}", row[key], step)


def _one(name: str, scn: Scenario, folder: Path, acquirer: Acquirer, rerun: str) -> dict:
    base = {"run": name, "eye": scn.eye.preset, "trajectory": scn.trajectory.name,
            "spacing": scn.trajectory.spacing, "cc": scn.pipeline.curvature_correction}
    recorder = make_recorder(rerun, name, folder / "recording.rrd")
    try:
        output = run(scn, acquirer, recorder)
    except OctregError as exc:
        recorder.discard()
        return base | write_failure(folder, scn, exc)
    except BaseException:
        recorder.discard()
        raise
    recorder.close()
    write_json(folder / "result.json", output.figures | {"status": "ok"})
    write_npz(folder / "distances.npz", distances=output.distances, in_crop=output.in_crop)
    icp_status = output.figures["icp"]["status"]
    status = "ok" if icp_status == "ok" else f"ICP stopped early, pose kept: {icp_status}"
    return base | {"status": status} | _row_figures(output.figures)


def _row_figures(f: dict) -> dict:
    row = {k: f[k] for k in COLUMNS if k in f}
    row.update({f"t_{k}_s": v for k, v in f["timings_s"].items()})
    return row


def write_table(path: Path, rows: list[dict]) -> None:
    """sweep.csv, written atomically."""
    write_csv(path, rows, COLUMNS)
