"""What a targeting run adds to its registration's recording (``scenarios.record``): each
site's approach as the tip really took it, the intended tip positions and where the tips
stopped (world, the eye at rest), where the robot was sent (its measured frame), and a
summary."""

from __future__ import annotations

import numpy as np


def record_targeting(rec, output, tracks: list[np.ndarray]) -> None:
    """``output``: the runner's TargetingOutput; tracks: each site's (T, 3) true tip path."""
    if not rec.enabled:
        return
    for name, track in zip(output.sites.names, tracks):
        rec.path(f"/world/targeting/{name}/approach", track, color=(255, 90, 90))
    rec.points("/world/targeting/intended", output.targets, color=(60, 255, 120), radius=40e-6)
    rec.points("/world/targeting/sent", output.aims.aims, color=(80, 220, 255), radius=30e-6)
    rec.points("/world/targeting/stopped", output.tips, color=(255, 60, 60), radius=40e-6)
    f = output.figures
    rec.scalar("/metrics/targeting_error_um", f["targeting_error_um"])
    rec.scalar("/metrics/min_margin_um", f["min_margin_um"])
    rec.text("/targeting/summary",
             f"# {f['scenario']['name']}: targeting\nmean 3-D error "
             f"{f['targeting_error_um']:.1f} µm over {f['n_sites']} sites; least retina margin "
             f"{f['min_margin_um']:.0f} µm; touched: {f['n_touched']}")
