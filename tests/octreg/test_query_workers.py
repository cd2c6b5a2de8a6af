"""KD-tree query threads follow a batch worker's share of the cores (OMP_NUM_THREADS)."""

import numpy as np
import pytest

from octreg import chamfer_distance
from octreg._workers import query_workers


@pytest.mark.parametrize("value, expected", [(None, -1), ("1", 1), ("2", 2), ("0", -1),
                                             ("x", -1), (" 3 ", 3)])
def test_the_thread_count_comes_from_omp_num_threads(monkeypatch, value, expected):
    if value is None:
        monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    else:
        monkeypatch.setenv("OMP_NUM_THREADS", value)
    assert query_workers() == expected


def test_the_distances_do_not_depend_on_it(monkeypatch):
    rng = np.random.default_rng(0)
    a, b = rng.random((2000, 3)), rng.random((1500, 3))
    out = []
    for value in ("1", "2"):
        monkeypatch.setenv("OMP_NUM_THREADS", value)
        out.append(chamfer_distance(a, b))
    assert out[0] == out[1]
