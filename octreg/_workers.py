"""Threads of the KD-tree queries (scipy's ``workers``): OMP_NUM_THREADS when it is set, a
batch worker's share of the cores (``scenarios.threads.limit_threads`` exports it, as Ray does
for its actors), else every core. The distances do not depend on it; N workers each running
every core's worth of query threads only make the cores contend."""

from __future__ import annotations

import os


def query_workers() -> int:
    """The ``workers`` argument of a cKDTree query: a positive thread count, or -1 (all)."""
    value = os.environ.get("OMP_NUM_THREADS", "").strip()
    return int(value) if value.isdigit() and int(value) > 0 else -1
