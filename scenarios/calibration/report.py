"""Reports of calibration runs: seed 001's Tables I and II with ours beside the paper's, the
per-target errors as a picture, the B-scan of a reached target (Fig. 4), and the studies
(error against the number of calibration points, tip noise, fan distortion) of a sweep.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping
from functools import cache
from importlib.resources import files
from pathlib import Path
from types import MappingProxyType

import numpy as np

from ..io import write_text
from ..registration.report import fmt_number
from .schema import TIP_SOURCES

_AXES = ("U", "V", "W", "L2")


@cache
def reference_tables() -> Mapping[tuple[str, str, str], tuple[float, ...]]:
    """Seed 001's tables keyed by (target, tip, table): I_mean -> (U, V, W, L2 voxels, U, V,
    W, L2 µm); II_rmse -> (U, V, W, L2 µm). Read once, read-only."""
    text = files("scenarios").joinpath("reference/seed001_tables.csv").read_text()
    out = {}
    for r in csv.DictReader(text.splitlines()):
        keys = ("u_vox", "v_vox", "w_vox", "l2_vox", "u_um", "v_um", "w_um", "l2_um")
        vals = tuple(float(r[k]) for k in keys if r[k] != "")
        out[(r["target"], r["tip"], r["table"])] = vals
    return MappingProxyType(out)


def _rows(f: dict) -> list[tuple[str, dict, str | None]]:
    """(label, table, paper tip row) in display order: each pass, its exact-tip variant, its
    true (physical) errors."""
    rows = []
    for label, table in f["tables"].items():
        if label.endswith("_exact_tip"):
            continue
        tip = label if label in TIP_SOURCES else None
        rows.append((label, table, tip))
        rows.append((f"{label}, exact tip", f["tables"][f"{label}_exact_tip"], None))
        rows.append((f"{label}, true (physical)", f["true"][label], None))
    return rows


def tables_markdown(f: dict) -> str:
    """Tables I and II of one calibration run: ours, and the paper's where it has the row."""
    ref = reference_tables()
    target = f["target"]
    head1 = ("| tips | U vox | V vox | W vox | L2 vox | U µm | V µm | W µm | L2 µm | n |\n"
             "|---|---|---|---|---|---|---|---|---|---|")
    head2 = ("| tips | U µm | V µm | W µm | L2 µm |\n|---|---|---|---|---|")
    t1, t2 = [head1], [head2]
    for label, t, tip in _rows(f):
        t1.append(f"| {label} | " + " | ".join(fmt_number(v) for v in t["mean_vox"] + t["mean_um"])
                  + f" | {t['n']}{_missing(t)} |")
        t2.append(f"| {label} | " + " | ".join(f"{fmt_number(r)} ± {fmt_number(s)}" for r, s in
                                                zip(t["rmse_um"], t["std_um"])) + " |")
        if tip and (target, tip, "I_mean") in ref:
            t1.append(f"| *seed 001, {tip}* | "
                      + " | ".join(f"*{v:g}*" for v in ref[(target, tip, "I_mean")]) + " | |")
            t2.append(f"| *seed 001, {tip}* | "
                      + " | ".join(f"*{v:g}*" for v in ref[(target, tip, "II_rmse")]) + " |")
    return ("### Table I: mean error, voxels and µm\n\n" + "\n".join(t1)
            + "\n\n### Table II: RMSE ± std, µm\n\n" + "\n".join(t2))


def _missing(t: dict) -> str:
    return f" ({t['n_missing']} not found)" if t.get("n_missing") else ""


def calibration_markdown(f: dict) -> str:
    """The maps (residual RMS per source), the detector against the truth, dewarping."""
    lines = [f"- {f['n_calibration_points']} calibration volumes, {f['n_volumes']} volumes in "
             f"all; voxel {', '.join(f'{v:.2f}' for v in f['voxel_um'])} µm (U, V, W); "
             f"largest servo error after settling {f['servo_error_um_max']:.2f} µm"]
    for source, c in f["calibration"].items():
        lines.append(f"- {source} map ({c['model']}): residual RMS {c['rmse_um']:.1f} µm, "
                     f"point-spread condition {c['condition']:.1f}")
    d = f.get("detection")
    if d and d.get("n"):
        lines.append(
            f"- detector vs the true outermost needle point, {d['n']} volumes "
            f"({d['n_missing']} without a tip): bias "
            f"({', '.join(f'{b:.1f}' for b in d['bias_um'])}) µm, spread "
            f"({', '.join(f'{s:.1f}' for s in d['std_um'])}) µm, largest {d['max_l2_um']:.1f} "
            f"µm; a constant bias is absorbed by the map, the spread is not")
    dw = f.get("dewarping")
    if dw:
        lines.append(f"- dewarping (eqs. 3-4) removes {dw['removed_um']:.1f} µm of mean L2 "
                     f"error: {dw['mean_l2_um_off']:.1f} µm without, {dw['mean_l2_um_on']:.1f} "
                     f"µm with (true physical error {dw['true_mean_l2_um_off']:.1f} → "
                     f"{dw['true_mean_l2_um_on']:.1f} µm)")
    return "\n".join(lines)


def errors_png(f: dict, out: Path) -> Path:
    """Per-target L2 errors of every pass (image space, exact tip, true), with seed 001's mean
    of the same tip source as a dashed line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref = reference_tables()
    rows = _rows(f)
    fig, ax = plt.subplots(figsize=(7.0, 0.45 * len(rows) + 1.4), dpi=120)
    for i, (label, t, tip) in enumerate(rows):
        l2 = np.asarray(t["l2_um"], dtype=float)
        ax.plot(l2, np.full(len(l2), i), "o", alpha=0.7, color=f"C{i // 3}")
        ax.plot([np.nanmean(l2)] * 2, [i - 0.3, i + 0.3], "k-", lw=2)
        if tip and (f["target"], tip, "I_mean") in ref:
            paper = ref[(f["target"], tip, "I_mean")][7]
            ax.plot([paper] * 2, [i - 0.4, i + 0.4], "--", color="grey")
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.invert_yaxis()
    ax.set_xlabel("target error L2 [µm] (bar: mean; dashed: seed 001's mean)")
    ax.set_title(f"{f['scenario']['name']}: {len(rows[0][1]['l2_um'])} targets")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def bscan_png(bscan: np.ndarray, voxel_um, marks: dict, title: str, out: Path,
              half_window_um: float = 400.0) -> Path:
    """A (V, U) B-scan at true aspect with marked points {label: (u_um, v_um)} (Fig. 4),
    shown ``half_window_um`` around the first mark."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    du, dv = voxel_um[0], voxel_um[1]
    V, U = bscan.shape
    u0, v0 = next(iter(marks.values()))
    fig, ax = plt.subplots(figsize=(6.0, 6.0), dpi=120)
    ax.imshow(bscan, cmap="gray", extent=(0, U * du, V * dv, 0), vmin=0, vmax=255,
              interpolation="nearest")
    ax.set_xlim(max(u0 - half_window_um, 0), min(u0 + half_window_um, U * du))
    ax.set_ylim(min(v0 + half_window_um, V * dv), max(v0 - half_window_um, 0))
    for (label, (u, v)), style in zip(marks.items(), ("g+", "mx", "c1")):
        ax.plot(u, v, style, ms=12, mew=2, label=label)
    ax.set_xlabel("U [µm]")
    ax.set_ylabel("V [µm]")
    ax.set_title(title)
    ax.legend(loc="upper right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out


def write_run_report(folder: Path, f: dict, pictures: list[str]) -> Path:
    """report.md of one calibration run."""
    parts = [f"# {f['scenario']['name']}: OCT-to-robot calibration ({f['target']})\n",
             tables_markdown(f), "", "## Calibration\n", calibration_markdown(f), "",
             *[f"![{p}]({p})" for p in pictures]]
    out = Path(folder) / "report.md"
    write_text(out, "\n".join(parts) + "\n")
    return out


def save_run(folder: Path, out) -> list[Path]:
    """result.json's companions for one calibration run (a ``CalibOutput``): errors.png, the
    B-scan of the first target of every pass, report.md. Returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    f = out.figures
    pictures = [errors_png(f, folder / "errors.png").name]
    for label, p in out.passes.items():
        if not p.shots:
            continue
        s, t = p.shots[0], out.targets.image[0] * 1e6
        marks = {"target": (t[0], t[1]),
                 "true tip": tuple(s.truth.top_displayed[:2] * 1e6)}
        found = s.tips[p.source]
        if np.isfinite(found).all():
            marks["found tip"] = tuple(found[:2] * 1e6)
        name = f"bscan_{label}_target0.png"
        bscan_png(s.bscan, f["voxel_um"], marks, f"{label}: target 0, B-scan w = {s.bscan_w}",
                  folder / name)
        pictures.append(name)
    report = write_run_report(folder, f, pictures)
    return [folder / p for p in pictures] + [report]
