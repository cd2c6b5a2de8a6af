import numpy as np
import pytest

from octreg import (
    R_ZUP_OCT,
    ConfigurationError,
    InvalidCloudError,
    cscan_surface,
    iioct_points,
    mscan_distances,
    to_zup,
)


def _volume():
    """(U, V, W) = (12, 40, 7) volume; a bright layer from v = surf(u, w) down 5 pixels, speckle
    below threshold above it; one A-scan without any bright pixel."""
    rng = np.random.default_rng(0)
    u, w = np.meshgrid(np.arange(12), np.arange(7), indexing="ij")
    surf = 10 + (u + 2 * w) % 17
    vol = rng.integers(0, 60, size=(12, 40, 7)).astype(np.uint8)
    v = np.arange(40)[None, :, None]
    layer = (v >= surf[:, None, :]) & (v < surf[:, None, :] + 5)
    vol[layer] = 200
    vol[3, :, 4] = 10
    return vol, surf


def test_cscan_first_bright_pixel():
    vol, surf = _volume()
    size = (24.4e-6, 2.8e-6, 97.6e-6)
    pts = cscan_surface(vol, size, threshold=128)
    assert len(pts) == 12 * 7 - 1                               # the dark A-scan has no point
    idx = np.rint(pts / size).astype(int)
    np.testing.assert_array_equal(idx[:, 1], surf[idx[:, 0], idx[:, 2]])
    np.testing.assert_allclose(pts[0], [0.0, surf[0, 0] * 2.8e-6, 0.0])


def test_mscan_distances_with_dropouts():
    m = np.zeros((4, 100))
    m[0, 30:] = 1.0
    m[1, 99] = 1.0
    m[3, 0] = 1.0
    d = mscan_distances(m, 12.5e-6, threshold=0.5, offset=1e-3)
    np.testing.assert_allclose(d[[0, 1, 3]], [1e-3 + 30 * 12.5e-6, 1e-3 + 99 * 12.5e-6, 1e-3])
    assert np.isnan(d[2])


def test_eq1_iioct_points():
    x = np.array([[0.0, 0, 0], [1e-3, 2e-3, 3e-3]])
    v = np.array([[0.0, 0, -2.0], [0.0, 3.0, 4.0]])
    p = iioct_points(x, v, [1e-3, 5e-3])
    np.testing.assert_allclose(p, [[0, 0, -1e-3], [1e-3, 5e-3, 7e-3]])


def test_zup_frame_is_right_handed_and_flips_depth():
    assert np.linalg.det(R_ZUP_OCT) == pytest.approx(1.0)
    np.testing.assert_allclose(to_zup([[1.0, 2.0, 3.0]]), [[1.0, 3.0, -2.0]])


@pytest.mark.parametrize("call", [
    lambda: cscan_surface(np.zeros((4, 4)), (1, 1, 1), 1),
    lambda: cscan_surface(np.zeros((4, 4, 4)), (1, 1), 1),
    lambda: cscan_surface(np.zeros((4, 4, 4)), (1, 0, 1), 1),
    lambda: mscan_distances(np.zeros(5), 1e-6, 1),
    lambda: iioct_points(np.zeros((2, 3)), np.ones((3, 3)), np.ones(2)),
    lambda: iioct_points(np.zeros((2, 3)), np.zeros((2, 3)), np.ones(2)),
    lambda: iioct_points(np.zeros((2, 3)), np.ones((2, 3)), [1.0, np.nan]),
    lambda: iioct_points(np.zeros((2, 3)), np.ones((2, 3)), [1.0, -1.0]),
])
def test_bad_input_raises(call):
    with pytest.raises(InvalidCloudError, match="expected"):
        call()


@pytest.mark.parametrize("call", [
    lambda: mscan_distances(np.zeros((2, 5)), 0.0, 1),
    lambda: mscan_distances(np.zeros((2, 5)), "1e-6", 1),
    lambda: mscan_distances(np.zeros((2, 5)), 1e-6, np.nan),
    lambda: mscan_distances(np.zeros((2, 5)), 1e-6, 1, offset=None),
    lambda: cscan_surface(np.zeros((4, 4, 4)), (1, 1, 1), "bright"),
])
def test_bad_settings_raise(call):
    with pytest.raises(ConfigurationError, match="expected"):
        call()
