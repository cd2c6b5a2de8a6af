"""The report of one targeting run: report.md (the registration it built on, one row per site,
the summary) and targets.png (each site's B-scan in the diagnostic OCT with the pick, the
intended tip position and where the tip stopped)."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..io import atomic_write, write_text
from ..registration.report import fmt_number

COLUMNS = (("site", "name"), ("x, y (mm)", None), ("standoff (mm)", "standoff_mm"),
           ("3-D (µm)", "error_um"), ("lateral (µm)", "lateral_um"),
           ("axial (µm)", "axial_um"), ("margin (µm)", "margin_um"),
           ("least margin (µm)", "min_margin_um"), ("touched", "touched"),
           ("pick (µm)", "pick_error_um"), ("mapped site (µm)", "mapping_error_um"),
           ("reach (s)", "reach_time_s"))
WINDOW = 0.6e-3            # [m] half-width of a site's B-scan crop
ABOVE, BELOW = 1.3e-3, 0.3e-3   # [m] of depth shown above and below the picked surface


def save_report(folder: Path, output) -> None:
    """report.md and targets.png of a ``runner.TargetingOutput`` into ``folder``."""
    write_text(folder / "report.md", report_markdown(output.figures))
    targets_png(output, folder / "targets.png")


def report_markdown(f: dict) -> str:
    """The run's Markdown report from its figures (result.json)."""
    s = f["scenario"]
    lines = [f"# {s['name']}: targeting ({f.get('world', '')} world, seed {s['seed']})", "",
             f"Registration ({s['trajectory']['name']} {s['trajectory']['spacing']}, "
             f"{f['acquisition_time_s']:.1f} s of robot time): true TRE "
             f"{f['tre_um']:.1f} µm, MFME {f['mfme_um']:.1f} µm, CD {f['cd_um']:.1f} µm "
             f"(floor {f.get('cd_floor_um', float('nan')):.1f} µm). Map: "
             f"{f['targeting_registration']}.", "",
             f"**Targeting error {f['targeting_error_um']:.1f} µm** (mean 3-D over "
             f"{f['n_sites']} sites; max {f['targeting_error_max_um']:.1f}, lateral "
             f"{f['targeting_lateral_um']:.1f}, |axial| {f['targeting_axial_um']:.1f}); least "
             f"retina margin {f['min_margin_um']:.0f} µm; sites touched: {f['n_touched']}.", "",
             "| " + " | ".join(c for c, _ in COLUMNS) + " |",
             "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_cell(r, key) for _, key in COLUMNS) + " |" for r in f["sites"]]
    lines += ["", "Axial: along the instrument's axis, + deeper (toward the retina). Margin: "
              "the end face's clearance from the retina or a wire where the tip stopped; least "
              "margin: on the whole approach. Pick: the picked surface voxel's true place from "
              "the site; mapped site: the registration's map of the pick from the site's true "
              "place in the robot's frame.", ""]
    return "\n".join(lines)


def _cell(r: dict, key: str | None) -> str:
    if key is None:
        return f"{r['x_mm']:.2f}, {r['y_mm']:.2f}"
    if key == "touched":
        return ", ".join(r["touched_parts"]) if r["touched"] else "no"
    return str(r[key]) if isinstance(r[key], str) else fmt_number(r[key])


def targets_png(output, out: Path) -> Path:
    """Each site's B-scan crop (the slow-axis index of its pick) with the pick (cyan), the
    intended tip position (green) and the stopped tip (red) displayed where the OCT shows them;
    the title gives the part of the error across the B-scan's plane (along W), which the
    picture cannot show."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cscan = output.registration.context.oct_cloud.cscan
    k = len(output.sites.names)
    cols = min(k, 3)
    fig, axes = plt.subplots((k + cols - 1) // cols, cols, figsize=(3.6 * cols, 3.4 * (
        (k + cols - 1) // cols)), dpi=100, squeeze=False)
    targets = cscan.truth.world_to_image(output.targets)
    tips = cscan.truth.world_to_image(output.tips)
    for i, ax in enumerate(axes.flat):
        if i < k:
            _panel(ax, cscan, output, i, targets[i], tips[i])
        else:
            ax.axis("off")
    f = output.figures
    fig.suptitle(f"{f['scenario']['name']}: targeting error {f['targeting_error_um']:.0f} µm "
                 f"(mean 3-D), least margin {f['min_margin_um']:.0f} µm", fontsize=10)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    return atomic_write(out, buf.getvalue())


def _slow_axis(cscan, voxel) -> np.ndarray:
    """(3,) unit world direction of the OCT's slow axis (W: across the B-scans) at a voxel."""
    p = np.array([voxel, np.add(voxel, (0, 0, 1))], dtype=float) * cscan.voxel_size
    a, b = cscan.truth.image_to_world(p)
    return (b - a) / np.linalg.norm(b - a)


def _panel(ax, cscan, output, i: int, target: np.ndarray, tip: np.ndarray) -> None:
    du, dv, _ = cscan.voxel_size
    u, v, w = output.picks.pixels[i]
    u0, u1 = max(0, int(u - WINDOW / du)), min(cscan.volume.shape[0], int(u + WINDOW / du) + 1)
    v0 = max(0, int(v - ABOVE / dv))
    v1 = min(cscan.volume.shape[1], int(v + BELOW / dv) + 1)
    img = cscan.volume[u0:u1, v0:v1, w].T
    ax.imshow(img, cmap="gray", aspect="auto",
              extent=(u0 * du * 1e3, u1 * du * 1e3, v1 * dv * 1e3, v0 * dv * 1e3))
    ax.plot(u * du * 1e3, v * dv * 1e3, "x", color="cyan", ms=8, label="pick")
    for p, style, label in ((target, "o", "intended tip"), (tip, "+", "tip stopped")):
        if np.all(np.isfinite(p)):
            ax.plot(p[0] * 1e3, p[1] * 1e3, style, mfc="none", ms=9, mew=1.5,
                    color="lime" if style == "o" else "red", label=label)
    r = output.figures["sites"][i]
    across = abs((output.tips[i] - output.targets[i]) @ _slow_axis(cscan, (u, v, w))) * 1e6
    ax.set_title(f"{r['name']}: {r['error_um']:.0f} µm, {across:.0f} across the B-scan "
                 f"({w})", fontsize=9)
    ax.set_xlabel("U (mm)", fontsize=8)
    ax.set_ylabel("depth V (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    if i == 0:
        ax.legend(fontsize=7, loc="lower left")
