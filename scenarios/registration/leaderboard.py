"""``eyesim leaderboard``: registration methods side by side over seed 000's Table 1
configurations (both eyes, T1/T2, S1–S3), each judged the same way (true TRE, MFME, CD beside
its floor, the method's time), with 95 % intervals over seeds.

A method is a ``pipeline.method`` value (``methods``) or one of the aliases of seed 000's
columns: "icp" (CC, then ICP: the paper's method), "icp_nocc" (its "w/o CC"), "cpd" (nonrigid
CPD instead of CC). Plugins get the raw clouds, so they run with CC off. The runs of one
configuration and seed share one acquisition (``sweep.acquisition_key``): every method sees
the same clouds.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..backends import Made
from ..batch import Planned, run_plan
from ..errors import ConfigurationError
from ..io import write_text
from ..overrides import with_values
from .execute import executor
from .montecarlo import cell_stats, failed, mean_ci_text, number
from .report import fmt_number
from .sweep import SweepFilter, acquisition_key, shipped

ALIASES = {"icp": ("icp", True), "icp_nocc": ("icp", False), "cpd": ("cpd", False)}
DEFAULT_METHODS = ("icp", "icp_nocc", "o3d_icp", "gicp", "fpfh_ransac", "cpd")
FIGURES = ("tre_um", "mfme_um", "cd_um", "cd_floor_um", "t_method_s")
COLUMNS = ("run", "method", "eye", "trajectory", "spacing", "world", "seed", "status",
           *FIGURES, "tre_reach_um", "acquisition_time_s")


def method_assignments(method: str) -> dict:
    """The scenario keys a leaderboard method sets."""
    name, cc = ALIASES.get(method, (method, False))
    return {"pipeline.method": name, "pipeline.curvature_correction": cc}


def plan_leaderboard(methods: list[str], flt: SweepFilter, seeds: list[int],
                     sets: list[str] = ()) -> list[Planned]:
    """Every admitted shipped configuration x seed x method (every scenario validated here,
    so a bad method name fails before any run)."""
    if len(set(methods)) < len(methods) or not methods:
        raise ConfigurationError(f"--methods: expected distinct method names, got {methods}")
    runs = []
    for stem, scn in shipped(flt, sets=sets):
        for s in seeds:
            for m in methods:
                one = with_values(scn, method_assignments(m) | {"seed": s})
                labels = {"run": f"{stem}_{_slug(m)}_seed{s}", "method": m,
                          "eye": one.eye.preset, "trajectory": one.trajectory.name,
                          "spacing": one.trajectory.spacing, "seed": s}
                runs.append(Planned(labels["run"], one, labels, share=acquisition_key(one)))
    return runs


def _slug(method: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "-", method)


def run_leaderboard(runs: list[Planned], out: Path,
                    progress: Callable[[int, str], None] = lambda done, name: None,
                    overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    """Run the plan into out/<run>/ and out/leaderboard.csv; the rows."""
    return run_plan(runs, Path(out), Made(executor), "leaderboard.csv", COLUMNS,
                    progress=progress, overwrite=overwrite, resume=resume, backend=backend)




def _median(values: list) -> str:
    s = cell_stats(values)
    if s["_values"] < 2:
        return fmt_number(s["_median"]) if s["_values"] else "n/a"
    return f"{fmt_number(s['_median'])} ({fmt_number(s['_q1'])}–{fmt_number(s['_q3'])})"


def _configurations(rows: list[dict]) -> list[tuple]:
    return sorted({(r.get("eye"), r.get("trajectory"), r.get("spacing")) for r in rows})


def _methods(rows: list[dict]) -> list[str]:
    return list(dict.fromkeys(r.get("method") for r in rows))         # in first-seen order


def overall_markdown(rows: list[dict]) -> str:
    """One line per method over every run, ranked by the median true TRE."""
    lines = ["| rank | method | runs | failed | true TRE | MFME | CD | CD floor | time (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    by = {m: [r for r in rows if r.get("method") == m] for m in _methods(rows)}
    order = sorted(by, key=lambda m: _rank_key(by[m]))
    for rank, m in enumerate(order, 1):
        rs = by[m]
        cells = [_median([r.get(f) for r in rs]) for f in FIGURES]
        lost = sum(failed(r) for r in rs)
        lines.append(f"| {rank} | {m} | {len(rs)} | {lost} ({lost / len(rs):.0%}) | "
                     + " | ".join(cells) + " |")
    return "\n".join(lines)


def _rank_key(rows: list[dict]) -> float:
    tre = [number(r.get("tre_um")) for r in rows]
    tre = [t for t in tre if np.isfinite(t)]
    return float(np.median(tre)) if tre else float("inf")


def configuration_markdown(rows: list[dict], figure: str = "tre_um") -> str:
    """Configurations down, methods across: ``figure`` as mean ± 95 % CI over seeds."""
    methods = _methods(rows)
    lines = ["| eye | trajectory | spacing | " + " | ".join(methods) + " |",
             "|---|---|---|" + "---|" * len(methods)]
    for eye, traj, spacing in _configurations(rows):
        here = [r for r in rows if (r.get("eye"), r.get("trajectory"),
                                    r.get("spacing")) == (eye, traj, spacing)]
        cells = [mean_ci_text([r.get(figure) for r in here if r.get("method") == m])
                 for m in methods]
        lines.append(f"| {eye} | {traj} | {spacing} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def write_leaderboard_report(folder: Path, rows: list[dict]) -> Path:
    """leaderboard.md (the ranking, then true TRE, MFME and CD per configuration) and
    leaderboard.png."""
    folder = Path(folder)
    seeds = sorted({r.get("seed") for r in rows}, key=str)
    worlds = sorted({str(r["world"]) for r in rows if r.get("world")})
    parts = [f"# Leaderboard ({', '.join(worlds)} world, {len(seeds)} seed(s))", "",
             "Medians (quartiles) over every configuration and seed; µm, time in s (the "
             "method's own stages: sphere fits, CC, alignment and ICP/CPD, or the plugin "
             "call). failed: the run failed, its ICP stopped early, or its true TRE exceeds 500 µm "
             "(`montecarlo.failed`).", "",
             overall_markdown(rows), ""]
    for fig, title in (("tre_um", "True TRE"), ("mfme_um", "MFME"), ("cd_um", "CD"),
                       ("cd_floor_um", "CD floor (perfect registration)")):
        parts += [f"## {title} (µm, mean ± 95 % CI over seeds)", "",
                  configuration_markdown(rows, fig), ""]
    parts += ["![true TRE per configuration: each seed a dot, the median a bar]"
              "(leaderboard.png)", ""]
    leaderboard_png(rows, folder / "leaderboard.png")
    return write_text(folder / "leaderboard.md", "\n".join(parts))


def leaderboard_png(rows: list[dict], out: Path) -> Path:
    """True TRE per configuration, one colour per method: every seed's value as a dot, the
    median as a bar (a log axis: a 95 % interval of three seeds would reach below zero)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    configs, methods = _configurations(rows), _methods(rows)
    fig, ax = plt.subplots(figsize=(9.0, 4.2), dpi=120)
    width = 0.8 / max(len(methods), 1)
    for k, m in enumerate(methods):
        colour = f"C{k % 10}"
        for i, c in enumerate(configs):
            v = _values(rows, m, c)
            x = i - 0.4 + width * (k + 0.5)
            ax.scatter(np.full(len(v), x), v, s=8, color=colour, alpha=0.6,
                       label=m if i == 0 else None)
            if len(v):
                ax.hlines(np.median(v), x - width / 2, x + width / 2, color=colour, lw=2)
    ax.set_yscale("log")
    ax.set_xticks(range(len(configs)), ["\n".join(map(str, c)) for c in configs], fontsize=7)
    ax.set_ylabel("true TRE (µm)")
    ax.grid(alpha=0.3, which="both", axis="y")
    ax.legend(fontsize=7, ncol=min(len(methods), 6))
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def _values(rows: list[dict], method: str, config: tuple) -> np.ndarray:
    """The finite true TREs [µm] of ``method``'s runs in ``config``."""
    v = np.array([number(r.get("tre_um")) for r in rows if r.get("method") == method
                  and (r.get("eye"), r.get("trajectory"), r.get("spacing")) == config])
    return v[np.isfinite(v)]
