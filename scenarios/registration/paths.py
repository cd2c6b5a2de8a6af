"""A user's iiOCT path from a CSV file (``trajectory.name = "my_path.csv"``)."""

from __future__ import annotations

import numpy as np

MM = 1e-3


def is_line_path(name: str) -> bool:
    """Whether the design ``trajectory.name`` is a line (R1's strokes, a CSV path) rather than
    a path that surrounds an area about the fovea (T1, T2, T3)."""
    return name == "R1" or name.endswith(".csv")


def read_waypoints(path: str) -> tuple[tuple[float, float], ...]:
    """The waypoints [m] of a CSV of x_mm, y_mm rows ('#' comments): eye frame, the tangent
    plane at the fovea, +x nasal. ValueError naming the file and what is wrong."""
    try:
        data = np.loadtxt(path, delimiter=",", ndmin=2, comments="#")
    except (OSError, ValueError) as exc:
        raise ValueError(f"{path!r}: expected a readable CSV of x_mm, y_mm rows ('#' "
                         f"comments), got: {exc}") from None
    if data.shape[1] != 2 or len(data) < 2 or not np.isfinite(data).all():
        raise ValueError(f"{path!r}: expected >= 2 rows of two finite numbers (x_mm, y_mm), "
                         f"got shape {data.shape}")
    return tuple((float(x) * MM, float(y) * MM) for x, y in data)
