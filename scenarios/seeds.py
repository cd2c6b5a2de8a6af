"""Random streams: one independent ``numpy.random.Generator`` per purpose, all spawned from a
scenario's one seed, so a run gives the same figures alone or inside a batch."""

from __future__ import annotations

import numpy as np

# every kind of run's streams apart from every other's of the same seed (None: the
# registration's acquisition streams); one registry, so no two kinds share one by accident
DOMAINS = {"calibration": 1, "eye": 2, "targeting": 3}


def streams(seed: int, names: tuple[str, ...],
            domain: int | None = None) -> dict[str, np.random.Generator]:
    """One independent Generator per purpose in ``names``, all from ``seed``; ``domain`` keeps
    the streams of one kind of run (``DOMAINS``) apart from another's (None)."""
    root = np.random.SeedSequence(seed if domain is None else [seed, domain])
    return {name: np.random.default_rng(s) for name, s in zip(names, root.spawn(len(names)))}
