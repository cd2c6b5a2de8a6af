"""``eyesim budget``: the error budget of targeting runs. Each targeting scenario runs with
every error source (the realistic world as given), then with one source switched off at a
time, then with all off; what a source adds to the final tip error is the mean error with it
on minus the mean error with it off (seeds paired), and its share sqrt(e_all^2 - e_off^2)
where the errors add in quadrature.

The sources and the keys that switch each off (``SOURCES``):
- registration: the OCT -> robot map of the simulator's truth instead of the registration's
  (``targeting.registration = "exact"``: an evaluation oracle, never a pipeline input);
- annotation and picking: the landmarks, fiducials and site picks exact (the pick still snaps
  to the OCT's A-scan grid and its segmented surface);
- kinematics and calibration: an exact robot model (no calibration error, compliance or
  backlash; the rig's own encoders stay: SHER's 1 µm steps and 0.1 µm noise);
- eye motion: a fixed eye (no turning under the trocar, no heartbeat or breathing);
- eye deformation: no change of the eye between the diagnostic OCT and surgery;
- the last row switches every one of these off at once in the ideal world (its own OCT field,
  10 mm, and the RCM robot kinematic): what is left is the pick's quantisation on the A-scan
  grid and the servo's tolerance.

Only runs that finished "ok" enter the figures; the "not ok" column counts the others.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..backends import Made
from ..batch import Planned, run_plan
from ..io import write_text
from ..overrides import with_values
from ..registration.montecarlo import cell_stats, mean_ci_text, number
from ..registration.worlds import EFFECTS, world_value
from .execute import executor

ALL, NONE = "all sources", "none (ideal world, exact map and picks)"
_EXACT_PICKS = {"annotation.fovea": "gaussian", "annotation.onh": "gaussian",
                "annotation.fiducials": "gaussian", "oct.annotation_noise_um": 0.0,
                "targeting.pick_noise_um": 0.0}
SOURCES = {
    "registration": {"targeting.registration": "exact"},
    "annotation and picking": _EXACT_PICKS,
    "kinematics and calibration": {"robot.error": False},
    "eye motion": {"eye.mobile": False, "eye.heartbeat_um": 0.0, "eye.breathing_um": 0.0},
    "eye deformation": None,          # the world's "deformation" effect at its ideal values
}
FIGURES = ("targeting_error_um", "targeting_lateral_um", "targeting_axial_um", "tre_um",
           "site_mapping_error_um", "min_margin_um", "n_touched")
COLUMNS = ("run", "file", "eye", "source_off", "seed", "status", *FIGURES)


def switched_off(scn, source: str) -> dict:
    """The scenario keys that switch ``source`` off (``SOURCES``; ALL: none; NONE: all)."""
    if source == ALL:
        return {}
    if source == NONE:
        every = {k: v for s in SOURCES for k, v in switched_off(scn, s).items()}
        return {"world": "ideal"} | every
    keys = SOURCES[source]
    if keys is None:
        preset = scn.eye.preset
        keys = {f"{s}.{k}": world_value("ideal", preset, s, k) for s, k in EFFECTS["deformation"]}
    return keys


def plan_budget(scenarios: list[tuple[str, object]], seeds: list[int]) -> list[Planned]:
    """Every (stem, targeting scenario) x source row x seed, validated here; the runs of one
    file and seed share a worker (and its acquisitions where the row leaves them alone)."""
    runs = []
    for stem, scn in scenarios:
        for source in (ALL, *SOURCES, NONE):
            for s in seeds:
                one = with_values(scn, switched_off(scn, source) | {"seed": s})
                name = f"{stem}_{_slug(source)}_seed{s}"
                labels = {"run": name, "file": stem, "eye": scn.eye.preset,
                          "source_off": source, "seed": s}
                runs.append(Planned(name, one, labels, share=f"{stem}:{s}"))
    return runs


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "-" for c in text.split(" (")[0]).strip("-")


def run_budget(runs: list[Planned], out: Path,
               progress: Callable[[int, str], None] = lambda done, name: None,
               overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    """Run the plan into out/<run>/ and out/budget.csv; the rows."""
    return run_plan(runs, Path(out), Made(executor), "budget.csv", COLUMNS, progress=progress,
                    overwrite=overwrite, resume=resume, backend=backend)


def budget_markdown(rows: list[dict]) -> str:
    """Per file: one line per row of the budget, the mean targeting error ± 95 % CI over
    seeds with the source off, and what the source adds (paired over seeds)."""
    parts = []
    for stem in dict.fromkeys(r["file"] for r in rows):
        mine = [r for r in rows if r["file"] == stem]
        base = _by_seed(mine, ALL)
        parts += [f"## {stem} ({mine[0]['eye']})", "",
                  "| switched off | targeting error (µm) | lateral | abs. axial | true TRE | "
                  "least margin | touched | not ok | adds (µm) | quadrature share (µm) |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for source in dict.fromkeys(r["source_off"] for r in mine):
            everyone = [r for r in mine if r["source_off"] == source]
            here = [r for r in everyone if r.get("status") == "ok"]
            cells = [mean_ci_text([r.get(f) for r in here]) for f in FIGURES[:4]]
            least = [m for m in (number(r.get("min_margin_um")) for r in here) if np.isfinite(m)]
            touched = int(np.nansum([number(r.get("n_touched")) for r in here]))
            adds, share = _adds(base, _by_seed(mine, source)) if source != ALL else ("", "")
            least = f"{min(least):.0f}" if least else "n/a"
            parts.append(f"| {source} | " + " | ".join(cells) + f" | {least} | {touched} | "
                         f"{len(everyone) - len(here)} | {adds} | {share} |")
        parts.append("")
    return "\n".join(parts)


def _by_seed(rows: list[dict], source: str) -> dict:
    return {r["seed"]: number(r.get("targeting_error_um")) for r in rows
            if r["source_off"] == source and r.get("status") == "ok"}


def _adds(base: dict, off: dict) -> tuple[str, str]:
    """(e_all - e_off mean ± CI over the paired seeds, sqrt(mean e_all^2 - mean e_off^2))."""
    seeds = sorted(set(base) & set(off))
    if not seeds:
        return "n/a", "n/a"
    d = cell_stats([base[s] - off[s] for s in seeds])
    ci = "" if not np.isfinite(d["_ci95"]) else f" ± {d['_ci95']:.1f}"
    q = np.mean([base[s] ** 2 for s in seeds]) - np.mean([off[s] ** 2 for s in seeds])
    return f"{d['']:+.1f}{ci}", f"{np.sqrt(q):.1f}" if q > 0 else "0"


def write_budget_report(folder: Path, rows: list[dict]) -> Path:
    """budget.md and budget.png from the rows."""
    folder = Path(folder)
    seeds = sorted({r["seed"] for r in rows}, key=str)
    text = ["# Error budget of targeting", "",
            f"Mean over {len(seeds)} seed(s) ± 95 % CI; each row one error source switched "
            "off (scenarios.targeting.budget). adds: the mean error with every source on "
            "minus with this one off, paired over seeds; quadrature share: sqrt(e_all² − "
            "e_off²) (0 where switching it off does not lower the error).", "",
            budget_markdown(rows), "![targeting error per row](budget.png)", ""]
    budget_png(rows, folder / "budget.png")
    return write_text(folder / "budget.md", "\n".join(text))


def budget_png(rows: list[dict], out: Path) -> Path:
    """Targeting error per row of the budget, one panel per file: every seed a dot, the mean
    a bar."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    stems = list(dict.fromkeys(r["file"] for r in rows))
    fig, axes = plt.subplots(1, len(stems), figsize=(5.2 * len(stems), 3.8), dpi=110,
                             squeeze=False)
    for ax, stem in zip(axes[0], stems):
        mine = [r for r in rows if r["file"] == stem]
        sources = list(dict.fromkeys(r["source_off"] for r in mine))
        for i, source in enumerate(sources):
            v = np.array([number(r.get("targeting_error_um")) for r in mine
                          if r["source_off"] == source])
            v = v[np.isfinite(v)]
            ax.barh(i, v.mean() if len(v) else 0.0, color="C0" if i else "C3", alpha=0.5)
            ax.plot(v, np.full(len(v), i), "k.", ms=4)
        ax.set_yticks(range(len(sources)), [s.split(" (")[0] for s in sources], fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel("targeting error, mean 3-D (µm)")
        ax.set_title(f"{stem}: switched off", fontsize=9)
        ax.grid(alpha=0.3, axis="x")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
