"""Sweeps: many registration runs, one row each in ``sweep.csv``, every run's files in its own
folder. The default is seed 000's Table 1: T1/T2 x S1–S3 x CC off/on x both eyes (24 runs).

A plan on the batch engine (``scenarios.batch``), on any of its backends (this process, a
local pool, Ray). With Rerun on, every run writes its own ``recording.rrd`` and ``sweep.rrd``
holds the metrics as scalars over the runs. The runs of one eye, rig, OCT, world and seed share
an acquisition key (``acquisition_key``): a backend runs them in one worker with one
``Acquirer``, so each scene, OCT volume and dense iiOCT scan is made once. ``seeds`` repeats
every configuration (Monte Carlo; the report gives mean ± 95 % CI per Table 1 cell).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

from ..backends import Made
from ..batch import Planned, run_plan
from ..errors import ConfigurationError
from ..overrides import apply_sets, with_value
from ..record import make_recorder
from ..schema import load
from ..shipped import REGISTRATION_FILES
from .execute import executor
from .schema import Scenario

COLUMNS = ("run", "eye", "trajectory", "spacing", "cc", "world", "seed", "status", "tre_um",
           "tre_reach_um", "mfme_um", "cd_um", "cd_floor_um", "segmentation_error_um",
           "cd_um_trajectory", "crop_radius_mm", "evaluation_reference",
           "radius_iioct_mm", "radius_oct_before_cc_mm", "radius_oct_after_cc_mm",
           "n_iioct_points", "acquisition_time_s", "eye_rotation_max_deg",
           "rcm_deviation_max_um", "tracking_error_rms_um", "eye_motion_rms_um",
           "t_simulation_s", "t_sphere_fit_s",
           "t_curvature_correction_s", "t_initial_alignment_s", "t_icp_s",
           "t_metrics_s", "t_evaluation_s")


@dataclass(frozen=True)
class SweepFilter:
    """Which runs: values allowed per axis (None: all)."""

    trajectories: tuple[str, ...] = ("T1", "T2")
    spacings: tuple[str, ...] = ("S1", "S2", "S3")
    eyes: tuple[str, ...] = ("model_eye", "porcine")
    cc: tuple[bool, ...] = (False, True)


def shipped(flt: SweepFilter, seed: int | None = None,
            directory: Path = REGISTRATION_FILES,
            sets: list[str] = ()) -> list[tuple[str, Scenario]]:
    """(file stem, scenario) for every shipped scenario file whose eye, trajectory and spacing
    the filter admits; ``seed`` overrides the files' seeds, ``sets`` (KEY=VALUE texts) their
    keys."""
    out = []
    for path in sorted(Path(directory).glob("*.toml")):
        scn = apply_sets(load(path), list(sets))
        t = scn.trajectory
        if scn.eye.preset in flt.eyes and t.name in flt.trajectories \
                and t.spacing in flt.spacings:
            out.append((path.stem, scn if seed is None else
                        with_value(scn, "seed", seed)))
    return out


def plan_runs(flt: SweepFilter, seed: int | None = None,
              directory: Path = REGISTRATION_FILES, sets: list[str] = (),
              seeds: list[int] | None = None) -> list[Planned]:
    """Every shipped scenario file and CC value the filter admits, labelled for sweep.csv;
    ``sets``: KEY=VALUE texts applied to every file; ``seeds``: every configuration once per
    seed (run names end in ``_seed<s>``), instead of ``seed`` (one seed for every file)."""
    if seed is not None and seeds is not None:
        raise ConfigurationError(f"expected --seed or --seeds, got both (--seed {seed}, "
                                 f"--seeds {','.join(map(str, seeds))})")
    runs = []
    for stem, scn in shipped(flt, seed, directory, sets):
        for cc in flt.cc:
            changed = scn.model_copy(update={"pipeline": scn.pipeline.model_copy(
                update={"curvature_correction": cc})})
            name = f"{stem}_{'cc' if cc else 'nocc'}"
            for s in seeds if seeds is not None else [None]:
                one = changed if s is None else with_value(changed, "seed", s)
                runs.append(Planned(name if s is None else f"{name}_seed{s}", one,
                                    _labels(one), share=acquisition_key(one)))
    return runs


def parse_seeds(text: str) -> list[int]:
    """``--seeds``: "N" (seeds 0 .. N-1) or a comma-separated list "0,1,5" of distinct seeds;
    ConfigurationError otherwise."""
    items = [t.strip() for t in text.split(",")]
    values = [int(t) for t in items] if all(t.isdigit() for t in items) else []
    if not values or len(set(values)) < len(values) or ("," not in text and values[0] < 1):
        raise ConfigurationError(f"--seeds: expected a count N >= 1 (seeds 0..N-1) or a "
                                 f"comma-separated list of distinct seeds >= 0, got {text!r}")
    return values if "," in text else list(range(values[0]))


def acquisition_key(scn: Scenario) -> str:
    """The run's ``Planned.share`` key: the scenario as JSON without the sections that only
    the path, the annotator, the registration and its evaluation read (name, trajectory,
    annotation, pipeline, evaluation). Equal keys: the same eye, rig, OCT, world and seed,
    hence the same scene, OCT volume and dense T1 S1 scan (every trajectory's evaluation
    reference). A key that splits too finely only costs time: the Acquirer keys each product
    on the resolved specs."""
    data = scn.model_dump(mode="json")
    for section in ("name", "trajectory", "annotation", "pipeline", "evaluation"):
        data.pop(section, None)
    return json.dumps(data, sort_keys=True)


def _labels(scn: Scenario) -> dict:
    return {"eye": scn.eye.preset, "trajectory": scn.trajectory.name,
            "spacing": scn.trajectory.spacing, "cc": scn.pipeline.curvature_correction,
            "seed": scn.seed}


def sweep(runs: list[Planned], out: Path, rerun: str = "off",
          progress: Callable[[int, str], None] = lambda done, name: None,
          overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    """Run every planned run on ``backend`` (``scenarios.backends``; default: this process);
    write out/<name>/{result.json, distances.npz, slice.npz} and out/sweep.csv (every run
    folder present); returns the rows. ``progress(done, name)`` as in ``batch.run_plan``;
    ``resume`` skips runs already recorded for the same scenario and seed."""
    out = Path(out)
    overview = make_recorder("save" if rerun != "off" else "off", "sweep", out / "sweep.rrd")
    plan = [replace(r, labels={"run": r.name} | r.labels) for r in runs]
    try:
        rows = run_plan(plan, out, Made(executor), "sweep.csv", COLUMNS, rerun, progress,
                        on_row=lambda row, i: _log_overview(overview, row, i),
                        overwrite=overwrite, resume=resume, backend=backend)
    except BaseException:
        overview.discard()                      # the earlier sweep.rrd stays
        raise
    overview.close()
    return rows


def _log_overview(rec, row: dict, step: int) -> None:
    """The sweep's metrics as scalars over the runs (one series per eye and CC setting)."""
    tag = f"{row['eye']}/{'cc' if row['cc'] else 'nocc'}"
    for key in ("cd_um", "mfme_um", "tre_um"):
        if key in row:
            rec.scalar(f"/metrics/{tag}/{key}", row[key], step)

