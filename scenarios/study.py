"""Studies: one scenario file, one key varied over a list of values (and over seeds), every run
in its own folder, one row per run in ``study.csv``, the figures against the value in
``study.md`` and ``study.png``. Seed 001's calibration studies are the examples:

    eyesim study --scenario scenarios/files/calibration/board.toml \\
        --vary calibration.n_points=4,6,9,12,16,20 --repeats 3
    ... --vary tips.manual_noise_um=0,4,8,16,32
    ... --vary scanner.scan_length_mm=150,50,20,10     (fan distortion: sag X^2 / 2L)

Keys are dotted paths into the scenario (``section.key``; ``scenarios.overrides``); values are
TOML scalars. Every changed scenario is validated again, so a bad key or value is an error
before anything runs.
The table is rewritten atomically after every run (an interrupted study keeps what it did);
the runs go to any of the batch engine's backends, registration runs of one acquisition to one
worker (``registration.sweep.acquisition_key``), and ``resume`` skips what is recorded.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from .backends import Made
from .batch import Planned, run_plan
from .calibration.execute import executor as calibration_executor
from .errors import ConfigurationError
from .io import write_text
from .overrides import with_value
from .registration.execute import executor as registration_executor
from .registration.sweep import acquisition_key

CALIBRATION_FIGURES = ("mean_l2_um_manual", "mean_l2_um_automatic", "mean_l2_um_true",
                       "rmse_um_manual", "rmse_um_automatic")
REGISTRATION_FIGURES = ("tre_um", "tre_reach_um", "mfme_um", "cd_um", "cd_floor_um",
                        "radius_oct_after_cc_mm")


def plan_study(scn, key: str, values: list, repeats: int) -> list[Planned]:
    """Every value and seed s + 0..repeats-1 (s: the scenario's seed, or the value itself
    when the key is ``seed``), labelled for study.csv."""
    if repeats < 1:
        raise ConfigurationError(f"--repeats: expected an integer >= 1, got {repeats}")
    runs = []
    for value in values:
        changed = with_value(scn, key, value)
        for seed in range(changed.seed, changed.seed + repeats):
            name = f"{key}={_tag(value)}_seed{seed}"
            one = changed.model_copy(update={"seed": seed})
            share = acquisition_key(one) if one.kind == "registration" else None
            runs.append(Planned(name, one, {"run": name, "key": key, "value": value,
                                            "seed": seed}, share))
    return runs


def _tag(value) -> str:
    return str(value).replace("/", "_").replace(" ", "")


def run_study(runs: list[Planned], key: str, out: Path,
              progress: Callable[[int, str], None] = lambda done, n: None,
              overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    """Run every planned run on ``backend`` (``scenarios.backends``; default: this process);
    write out/<run>/result.json and out/study.csv; return rows. Registration runs of one
    acquisition share one Acquirer: a value that leaves the acquisition alone (an ICP or CPD
    setting) reuses the scene, the OCT volume and the iiOCT scans."""
    kind = runs[0].scenario.kind if runs else "registration"
    figures = CALIBRATION_FIGURES if kind == "calibration" else REGISTRATION_FIGURES
    columns = ("run", "key", "value", "seed", "status") + figures
    return run_plan(runs, out, _executor(kind), "study.csv", columns, progress=progress,
                    overwrite=overwrite, resume=resume, backend=backend)


def _executor(kind: str) -> Made:
    return Made(calibration_executor if kind == "calibration" else registration_executor)


def summarise(rows: list[dict]) -> list[dict]:
    """Per value: mean and std over seeds of every figure, runs ok / planned."""
    figures = [k for k in dict.fromkeys(k for r in rows for k in r)
               if k in CALIBRATION_FIGURES + REGISTRATION_FIGURES
               and any(np.isfinite(float(r.get(k, np.nan))) for r in rows)]
    out = []
    for value in dict.fromkeys(_hashable(r["value"]) for r in rows):
        sel = [r for r in rows if _hashable(r["value"]) == value]
        ok = [r for r in sel if r["status"] == "ok"]
        row = {"value": value, "runs": f"{len(ok)}/{len(sel)}"}
        for k in figures:
            vals = np.array([float(r[k]) for r in ok], dtype=float)
            row[k] = float(np.nanmean(vals)) if np.isfinite(vals).any() else float("nan")
            row[f"{k}_std"] = float(np.nanstd(vals)) if np.isfinite(vals).any() else float("nan")
        out.append(row)
    return out


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def write_study_report(folder: Path, rows: list[dict], key: str) -> Path:
    """study.md (mean ± std over seeds per value) and study.png."""
    folder = Path(folder)
    summary = summarise(rows)
    figures = [k for k in summary[0] if k in CALIBRATION_FIGURES + REGISTRATION_FIGURES]
    lines = [f"# Study: {key}\n", f"| {key} | runs | " + " | ".join(figures) + " |",
             "|" + "---|" * (len(figures) + 2)]
    for s in summary:
        cells = [f"{s[k]:.1f} ± {s[k + '_std']:.1f}" for k in figures]
        lines.append(f"| {s['value']} | {s['runs']} | " + " | ".join(cells) + " |")
    lines += ["", "Mean ± std over seeds; µm unless the name says otherwise.", "",
              "![study](study.png)"]
    _plot(summary, figures, key, folder / "study.png")
    out = folder / "study.md"
    write_text(out, "\n".join(lines) + "\n")
    return out


def _plot(summary: list[dict], figures: list[str], key: str, out: Path) -> None:
    """The figures in µm against the value: a number, a vector (plotted at its length: an
    offset's magnitude) or a label."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x, label, ticks = _abscissa([s["value"] for s in summary], key)
    fig, ax = plt.subplots(figsize=(6.4, 4.0), dpi=120)
    for k in (k for k in figures if not k.endswith("_mm")):          # the axis is in µm
        y = np.array([s[k] for s in summary])
        if np.isfinite(y).any():
            ax.errorbar(x, y, yerr=[s[k + "_std"] for s in summary], marker="o", capsize=3,
                        label=k)
    if ticks is not None:
        ax.set_xticks(x, ticks)
    ax.set_xlabel(label)
    ax.set_ylabel("µm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)


def _abscissa(values: list, key: str) -> tuple[list, str, list | None]:
    """(x positions, axis label, tick labels or None) of the studied values."""
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool)

    if all(number(v) for v in values):
        return list(values), key, None
    if all(isinstance(v, tuple) and all(number(c) for c in v) for v in values):
        return [float(np.linalg.norm(v)) for v in values], f"|{key}| (length)", None
    return list(range(len(values))), key, [str(v) for v in values]
