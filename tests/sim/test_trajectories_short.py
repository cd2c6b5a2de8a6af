"""The shorter designs: T3 (fovea and ONH patches, a ring), R1 (random strokes from the seed),
csv (a user's waypoints)."""

import numpy as np
import pytest

from sim.errors import ConfigurationError
from sim.trajectories import PATCH, R1_RADIUS, pattern

ONH = np.array([4.0e-3, 0.3e-3])


def _steps(p):
    return np.linalg.norm(np.diff(p.xy, axis=0), axis=1)


def test_t3_is_two_patches_and_a_ring_through_the_onh():
    p = pattern("T3", 150e-6, ONH)
    r = np.linalg.norm(p.xy, axis=1)
    ring = p.line == p.line.max()
    np.testing.assert_allclose(r[ring], np.linalg.norm(ONH), rtol=1e-12)
    per_side = int(round(PATCH / 150e-6)) + 1
    fovea = ~ring & (r < 2e-3)
    assert fovea.sum() == per_side ** 2 and np.abs(p.xy[fovea]).max() <= PATCH / 2 + 1e-12
    assert (np.linalg.norm(p.xy[~ring] - ONH, axis=1) <= PATCH / 2 * np.sqrt(2) + 1e-12).sum() \
        == per_side ** 2
    # the ring is sampled at the spacing, and it is the path's longest part
    assert _steps(p)[ring[1:] & ring[:-1]].max() <= 150e-6 + 1e-12
    # seed 000's widest T2 takes 16 s at 40 Hz; T3 at S2 less
    assert p.acquisition_time(150e-6 * 40) < 16.0


def test_r1_strokes_are_drawn_from_the_generator_and_pass_the_landmarks():
    a = pattern("R1", 150e-6, ONH, rng=np.random.default_rng(4))
    b = pattern("R1", 150e-6, ONH, rng=np.random.default_rng(4))
    c = pattern("R1", 150e-6, ONH, rng=np.random.default_rng(5))
    np.testing.assert_array_equal(a.xy, b.xy)
    assert not np.array_equal(a.xy, c.xy)
    np.testing.assert_array_equal(a.xy[0], [0.0, 0.0])                     # from the fovea
    assert np.linalg.norm(a.xy - ONH, axis=1).min() < 150e-6               # past the ONH
    assert np.linalg.norm(a.xy, axis=1).max() <= max(R1_RADIUS, np.linalg.norm(ONH)) + 1e-12
    assert _steps(a).max() <= 150e-6 + 1e-12
    with pytest.raises(ConfigurationError, match="Generator"):
        pattern("R1", 150e-6, ONH)


def test_csv_waypoints_are_joined_and_sampled_at_the_spacing():
    w = np.array([[0.0, 0.0], [3e-3, 0.0], [3e-3, 3e-3]])
    p = pattern("csv", 100e-6, ONH, waypoints=w)
    assert p.path_length == pytest.approx(6e-3, abs=1e-9)
    assert len(p.xy) == 61
    np.testing.assert_allclose(p.xy[30], [3e-3, 0.0], atol=1e-12)         # the corner kept
    for bad in (None, [[0.0, 0.0]], [[0.0, 0.0], [0.0, 0.0]], [[0.0, np.nan], [1e-3, 0.0]]):
        with pytest.raises(ConfigurationError, match="csv"):
            pattern("csv", 100e-6, ONH, waypoints=bad)
