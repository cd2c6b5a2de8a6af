"""The benchmarks' figures as rows: each bench's ``--json PATH`` writes the figures it prints,
each beside the anchor measured in the same run where it has one, and ``bench/run_all.py``
merges them into one table (``bench.md``, ``bench.json``).

A figure's ratio is value / anchor value (same unit); a speed-up is a figure of its own, in
"x", with its target.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from scenarios.io import atomic_write


@dataclass(frozen=True)
class Figure:
    """One measured figure: ``value`` [``unit``] of ``name`` in ``bench``, beside
    ``anchor_name``'s ``anchor_value`` (the same unit, measured in the same run; None: no
    anchor, or the anchor did not run) and ``target`` (a short text, e.g. "<= 0.5 s")."""

    bench: str
    name: str
    value: float | None
    unit: str
    anchor_name: str | None = None
    anchor_value: float | None = None
    target: str = ""

    @property
    def ratio(self) -> float | None:
        """value / anchor value, or None without both."""
        if self.value is None or not self.anchor_value:
            return None
        return self.value / self.anchor_value


def as_dict(fig: Figure) -> dict:
    """The figure's fields and its ratio, JSON-ready (non-finite numbers as None)."""
    d = asdict(fig) | {"ratio": fig.ratio}
    for key in ("value", "anchor_value", "ratio"):
        d[key] = _finite(d[key])
    return d


def _finite(v) -> float | None:
    return None if v is None or not math.isfinite(float(v)) else float(v)


def write_json(rows, path, extra: dict | None = None) -> Path:
    """``rows`` (Figures or dicts) as {"figures": [...], **extra} to ``path``, atomically (a
    temporary file beside it, then os.replace)."""
    data = (extra or {}) | {"figures": [r if isinstance(r, dict) else as_dict(r)
                                        for r in rows]}
    return write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def write_text(path, text: str) -> Path:
    """``text`` to ``path`` atomically (``scenarios.io.atomic_write``)."""
    return atomic_write(Path(path), text.encode())


def read_json(path) -> list[dict]:
    """The figure rows a bench wrote with ``write_json``."""
    return json.loads(Path(path).read_text())["figures"]


def machine() -> str:
    """CPU model, cores (all, and those this process may use), date and load average."""
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((x.split(":", 1)[1].strip() for x in fh if x.startswith("model name")),
                         "?")
    except OSError:                                  # not Linux
        model = "?"
    n = os.cpu_count()
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else n
    cores = f"{n} cores" if usable == n else f"{n} cores ({usable} usable)"
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"{model}, {cores}; {time.strftime('%Y-%m-%d %H:%M %Z')}; load average {load}"
