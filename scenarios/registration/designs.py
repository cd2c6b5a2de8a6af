"""``eyesim trajectories``: acquisition time against true TRE for the scan designs (seed 000's
T1 and T2, the shorter T3 and R1, any CSV path) at their spacings, over seeds, on one eye:
designs.csv, designs.md (mean ± 95 % CI per design) and designs.png (the trade-off).

T1 and T2 keep the scenario's source (by default subsampled from the dense S1 scan, as seed
000 does); the other designs are acquired along their own paths. The runs of one seed share
the scene, the OCT volume and the dense reference scan.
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
from .montecarlo import cell_stats, mean_ci_text, number
from .sweep import acquisition_key

DEFAULT_DESIGNS = ("T1:S1", "T1:S3", "T2:S3", "T3:S1", "T3:S2", "T3:S3", "R1:S2", "R1:S3")
FIGURES = ("acquisition_time_s", "tre_um", "mfme_um", "cd_um", "cd_floor_um")
COLUMNS = ("run", "design", "trajectory", "spacing", "seed", "status", *FIGURES)


def parse_designs(text: str) -> list[tuple[str, str]]:
    """"T1:S1,T3:S2,path.csv:S2" -> [(name, spacing), ...]; ConfigurationError otherwise."""
    out = []
    for item in (t.strip() for t in text.split(",") if t.strip()):
        name, sep, spacing = item.rpartition(":")
        if not sep or not name or spacing not in ("S1", "S2", "S3"):
            raise ConfigurationError(f"--designs: expected NAME:SPACING items (e.g. T3:S2, "
                                     f"path.csv:S3; spacings S1, S2, S3), got {item!r}")
        out.append((name, spacing))
    if not out or len(set(out)) < len(out):
        raise ConfigurationError(f"--designs: expected distinct designs, got {text!r}")
    return out


def plan_designs(scn, designs: list[tuple[str, str]], seeds: list[int]) -> list[Planned]:
    """Every design x seed of scenario ``scn`` (each scenario validated here)."""
    runs = []
    for s in seeds:
        for name, spacing in designs:
            source = scn.trajectory.source if name in ("T1", "T2") else "acquired"
            one = with_values(scn, {"trajectory.name": name, "trajectory.spacing": spacing,
                                    "trajectory.source": source, "seed": s})
            design = f"{Path(name).stem if name.endswith('.csv') else name} {spacing}"
            labels = {"run": f"{re.sub(r'[^A-Za-z0-9]+', '_', design)}_seed{s}",
                      "design": design, "trajectory": name, "spacing": spacing, "seed": s}
            runs.append(Planned(labels["run"], one, labels, share=acquisition_key(one)))
    return runs


def run_designs(runs: list[Planned], out: Path,
                progress: Callable[[int, str], None] = lambda done, name: None,
                overwrite: bool = False, resume: bool = False, backend=None) -> list[dict]:
    return run_plan(runs, Path(out), Made(executor), "designs.csv", COLUMNS,
                    progress=progress, overwrite=overwrite, resume=resume, backend=backend)


def _by_design(rows: list[dict]) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    for r in rows:
        out.setdefault(r.get("design"), []).append(r)
    return out


def write_designs_report(folder: Path, rows: list[dict]) -> Path:
    """designs.md and designs.png from the rows."""
    folder = Path(folder)
    lines = ["| design | runs | acquisition (s) | true TRE | MFME | CD | CD floor |",
             "|---|---|---|---|---|---|---|"]
    by = _by_design(rows)
    for design in sorted(by, key=lambda d: _mean(by[d], "acquisition_time_s")):
        rs = by[design]
        lines.append(f"| {design} | {len(rs)} | " + " | ".join(
            mean_ci_text([r.get(f) for r in rs]) for f in FIGURES) + " |")
    text = ["# Trajectory designs: acquisition time against true TRE", "",
            "Mean ± 95 % CI over seeds; µm unless marked. T1 and T2 as the scenario takes "
            "them (subsampled from the dense scan by default), the others acquired along "
            "their own paths, at spacing x the iiOCT rate.", "", *lines, "",
            "![designs](designs.png)", ""]
    designs_png(by, folder / "designs.png")
    return write_text(folder / "designs.md", "\n".join(text))


def _mean(rows: list[dict], key: str) -> float:
    """The mean of the finite ``key`` figures of the rows; inf for none (sorted last)."""
    mean = cell_stats([r.get(key) for r in rows])[""]
    return mean if np.isfinite(mean) else float("inf")


def designs_png(by: dict[str, list[dict]], out: Path) -> Path:
    """Each run a dot (acquisition time, true TRE), each design's mean a labelled cross."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.2), dpi=120)
    for k, (design, rs) in enumerate(sorted(by.items())):
        t = np.array([number(r.get("acquisition_time_s")) for r in rs])
        e = np.array([number(r.get("tre_um")) for r in rs])
        ok = np.isfinite(t) & np.isfinite(e)
        if ok.any():
            ax.scatter(t[ok], e[ok], s=12, alpha=0.5, color=f"C{k % 10}")
            ax.scatter(t[ok].mean(), e[ok].mean(), marker="x", s=60, color=f"C{k % 10}",
                       label=design)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("acquisition time (s)")
    ax.set_ylabel("true TRE (µm)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
