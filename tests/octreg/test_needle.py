import dataclasses

import numpy as np
import pytest

from octreg.errors import ConfigurationError, InvalidCloudError, OctregError
from octreg.needle import (
    NeedleNotFoundError,
    ThresholdTipDetector,
    TipDetection,
    TipDetector,
    block_counts,
    flat_layer_mask,
    locate_tip,
)

SHAPE = (128, 256, 128)                                   # (U, V, W), a quarter of seed 001's
FINE = np.array([3e-3 / 512, 3e-3 / 1024, 3e-3 / 512])    # seed 001 voxels: 0.75 mm field
COARSE = FINE * 4                                          # same grid over the full 3 mm
RADIUS = 40e-6                                             # 80 um outer diameter
THRESHOLD = 128


def _volume(rng, size, layer_depth=0.8, tilt=0.05):
    """Speckle background below threshold with sparse bright salt, and a bright flat layer
    (target board) at ``layer_depth`` of the depth range, tilted along U, 12 voxels thick."""
    vol = rng.integers(0, 100, size=SHAPE, dtype=np.uint8)
    salt = rng.random(SHAPE) < 2e-5
    vol[salt] = 220
    u = np.arange(SHAPE[0])[:, None, None] * size[0]
    v = np.arange(SHAPE[1])[None, :, None] * size[1]
    top = layer_depth * SHAPE[1] * size[1] + tilt * (u - SHAPE[0] * size[0] / 2)
    board = (v >= top) & (v < top + 12 * size[1])
    vol[np.broadcast_to(board, SHAPE)] = rng.integers(150, 256, size=int(
        np.broadcast_to(board, SHAPE).sum()), dtype=np.uint8)
    return vol


def _draw_needle(vol, size, tip, direction, rng):
    """Bright cylinder of RADIUS from outside the volume to ``tip`` along unit ``direction``,
    flat end at the tip; everything below it in its A-scans is shadowed (dark)."""
    idx = np.indices(SHAPE, dtype=np.float32).reshape(3, -1).T
    p = idx * size.astype(np.float32)
    rel = p - tip.astype(np.float32)
    s = rel @ direction.astype(np.float32)                  # <= 0 behind the tip
    radial = np.linalg.norm(rel - s[:, None] * direction.astype(np.float32), axis=1)
    inside = ((s <= 0) & (radial <= RADIUS)).reshape(SHAPE)
    deepest = np.where(inside.any(axis=1), SHAPE[1] - 1 - np.argmax(inside[:, ::-1], axis=1), -1)
    below = np.arange(SHAPE[1])[None, :, None] > deepest[:, None, :]
    shadow = below & (deepest[:, None, :] >= 0)
    vol[shadow] = rng.integers(0, 40, size=int(shadow.sum()), dtype=np.uint8)
    vol[inside] = rng.integers(170, 256, size=int(inside.sum()), dtype=np.uint8)
    return vol


def _random_needle(rng, size):
    """Tip in the central part of the volume, above the board; the needle comes down toward
    it at 10-35 degrees from a random azimuth (it enters through a side or the top)."""
    extent = np.array(SHAPE) * size
    tip = extent * np.array([rng.uniform(0.35, 0.65), rng.uniform(0.35, 0.55),
                             rng.uniform(0.35, 0.65)])
    az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(10, 35))
    direction = np.array([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)])
    return tip, direction


def _scene(seed, size, **layer):
    rng = np.random.default_rng(seed)
    vol = _volume(rng, size, **layer)
    tip, direction = _random_needle(rng, size)
    return _draw_needle(vol, size, tip, direction, rng), tip, direction


DETECTOR = ThresholdTipDetector(threshold=THRESHOLD)


@pytest.mark.parametrize("size", [FINE, COARSE], ids=["fine", "coarse"])
@pytest.mark.parametrize("seed", range(3))
def test_tip_found_within_a_voxel(seed, size):
    vol, tip, direction = _scene(seed, size)
    found = locate_tip(vol, size, DETECTOR)
    err_vox = np.abs(found.tip - tip) / size
    assert err_vox.max() <= 1.0, f"tip error {err_vox} voxels"     # asked: 2; ~0.3 seen
    np.testing.assert_allclose(found.tip_voxel, found.tip / size)
    assert found.axis @ direction > np.cos(np.deg2rad(2.0))       # oriented entry -> tip
    assert found.confidence == 1.0 and found.elongation > 3.0
    assert found.entry_clearance < 3 * size.max()
    assert found.bscan(vol).shape == (SHAPE[0], SHAPE[1])


def test_bscan_is_through_needle_centre():
    vol, tip, direction = _scene(11, FINE)
    found = DETECTOR.detect(vol, FINE)
    seg = (vol >= THRESHOLD) & ~flat_layer_mask(vol >= THRESHOLD, FINE, 400e-6, 20e-6)
    assert seg[:, :, found.bscan_w].any()
    assert 0 <= found.bscan_w < SHAPE[2]


def test_tip_resting_on_the_board():
    rng = np.random.default_rng(21)
    vol = _volume(rng, FINE, tilt=0.0)
    board_top = 0.8 * SHAPE[1] * FINE[1]
    el = 0.3
    # the lowest rim point of the flat end sits two voxels inside the board (touching it)
    tip = np.array([0.4e-3, board_top - RADIUS * np.cos(el) + 2.0 * FINE[1], 0.35e-3])
    direction = np.array([np.cos(el), np.sin(el), 0.0])
    found = DETECTOR.detect(_draw_needle(vol, FINE, tip, direction, rng), FINE)
    assert (np.abs(found.tip - tip) / FINE).max() <= 2.0


def _retina(rng, size, top):
    """Speckle background, a bright ILM band (15 um) at depth ``top`` [m], dim tissue below
    the threshold for 250 um, then a bright RPE band (30 um): two flat layers."""
    vol = rng.integers(0, 100, size=SHAPE, dtype=np.uint8)
    v = np.arange(SHAPE[1]) * size[1] - top
    for lo, hi, a, b in ((0, 15e-6, 150, 256), (15e-6, 250e-6, 40, 120),
                         (250e-6, 280e-6, 150, 256)):
        band = (v >= lo) & (v < hi)
        vol[:, band, :] = rng.integers(a, b, size=(SHAPE[0], int(band.sum()), SHAPE[2]),
                                       dtype=np.uint8)
    return vol


def test_needle_inside_the_retina_is_separated_from_its_surface():
    """The needle pierces the ILM: without layer removal needle and ILM are one flat blob."""
    rng = np.random.default_rng(22)
    top = 0.3e-3
    vol = _retina(rng, FINE, top)
    el, az = np.deg2rad(25.0), 0.4
    tip = np.array([0.45e-3, top + 120e-6, 0.4e-3])
    direction = np.array([np.cos(el) * np.cos(az), np.sin(el), np.cos(el) * np.sin(az)])
    vol = _draw_needle(vol, FINE, tip, direction, rng)
    found = DETECTOR.detect(vol, FINE)
    assert (np.abs(found.tip - tip) / FINE).max() <= 2.0
    with pytest.raises(NeedleNotFoundError, match="candidates"):
        dataclasses.replace(DETECTOR, remove_layers=False).detect(vol, FINE)


def test_flat_layer_alone_raises_with_threshold_in_message():
    vol = _volume(np.random.default_rng(5), FINE)
    with pytest.raises(NeedleNotFoundError, match=r"threshold 128, got \d+ bright voxels"):
        DETECTOR.detect(vol, FINE)
    with pytest.raises(NeedleNotFoundError, match="threshold 128"):           # no removal
        dataclasses.replace(DETECTOR, remove_layers=False).detect(vol, FINE)
    dark = np.random.default_rng(6).integers(0, 100, size=(32, 64, 32), dtype=np.uint8)
    with pytest.raises(NeedleNotFoundError, match="got 0 bright voxels"):
        DETECTOR.detect(dark, FINE)
    assert issubclass(NeedleNotFoundError, OctregError)


def test_needle_crossing_the_volume_has_no_tip():
    rng = np.random.default_rng(7)
    vol = _volume(rng, FINE)
    far = np.array([2.0e-3, 0.3e-3, 0.4e-3])                  # beyond the U = max face
    vol = _draw_needle(vol, FINE, far, np.array([1.0, 0.0, 0.0]), rng)
    with pytest.raises(NeedleNotFoundError, match="crosses the volume"):
        DETECTOR.detect(vol, FINE)


def test_interface_accepts_a_custom_detector():
    class Fixed:
        """A stand-in for a learned detector."""

        def detect(self, volume, voxel_size):
            tip = np.array([10.0, 20.0, 30.0]) * voxel_size
            return TipDetection(tip=tip, tip_voxel=tip / voxel_size, axis=np.array([1.0, 0, 0]),
                                n_voxels=0, bscan_w=30, confidence=0.9)

    vol = np.zeros((64, 64, 64), dtype=np.uint8)
    assert isinstance(Fixed(), TipDetector) and isinstance(DETECTOR, TipDetector)
    found = locate_tip(vol, FINE, Fixed())
    np.testing.assert_allclose(found.tip_voxel, [10, 20, 30])
    assert np.isnan(found.elongation)

    class Outside(Fixed):
        def detect(self, volume, voxel_size):
            return dataclasses.replace(super().detect(volume, voxel_size), tip=np.full(3, -1.0))

    with pytest.raises(NeedleNotFoundError, match="inside the volume"):
        locate_tip(vol, FINE, Outside())
    with pytest.raises(ConfigurationError, match="TipDetector"):
        locate_tip(vol, FINE, object())


def test_input_errors():
    vol = np.zeros((8, 8, 8), dtype=np.uint8)
    with pytest.raises(InvalidCloudError, match=r"\(U, V, W\)"):
        DETECTOR.detect(vol[0], FINE)
    with pytest.raises(InvalidCloudError, match="voxel_size"):
        DETECTOR.detect(vol, (1e-6, 0.0, 1e-6))
    with pytest.raises(InvalidCloudError, match="finite"):
        DETECTOR.detect(np.full((4, 4, 4), np.nan), FINE)
    with pytest.raises(InvalidCloudError, match="intensities"):
        DETECTOR.detect(vol.astype(bool), FINE)
    with pytest.raises(ConfigurationError, match="threshold"):
        ThresholdTipDetector(threshold=float("nan"))
    with pytest.raises(ConfigurationError, match="min_elongation"):
        ThresholdTipDetector(threshold=128, min_elongation=1.0)
    with pytest.raises(ConfigurationError, match="layer_window"):
        ThresholdTipDetector(threshold=128, layer_window=-1.0)
    with pytest.raises(ConfigurationError, match=">= 5 A-scans"):
        ThresholdTipDetector(threshold=128, layer_window=10e-6).detect(vol, FINE)


@pytest.mark.parametrize("seed", range(3))
def test_coarse_pass_changes_nothing_but_the_extent(seed):
    """The region of interest from the block counts gives the full-volume answer."""
    vol, _, _ = _scene(seed, FINE)
    coarse = ThresholdTipDetector(threshold=THRESHOLD, coarse_factor=4)
    full = ThresholdTipDetector(threshold=THRESHOLD, coarse_factor=1)
    assert coarse._region(vol >= THRESHOLD, FINE) is not None       # the coarse pass ran
    a, b = coarse.detect(vol, FINE), full.detect(vol, FINE)
    np.testing.assert_allclose(a.tip, b.tip, rtol=0, atol=1e-12)     # same voxels, so
    np.testing.assert_allclose(a.axis, b.axis, rtol=0, atol=1e-12)   # equal up to rounding
    assert (a.n_voxels, a.bscan_w, a.entry_clearance) == (b.n_voxels, b.bscan_w,
                                                          b.entry_clearance)


def test_coarse_pass_missing_the_needle_falls_back_to_the_full_volume(monkeypatch):
    """A region of interest without the needle (a coarse pass gone wrong) costs time only."""
    vol, tip, _ = _scene(4, FINE)
    corner = (slice(0, 20), slice(0, 20), slice(0, 20))
    monkeypatch.setattr(ThresholdTipDetector, "_region", lambda self, bright, size: corner)
    assert (np.abs(DETECTOR.detect(vol, FINE).tip - tip) / FINE).max() <= 1.0


def test_block_counts_against_a_reshaped_sum():
    rng = np.random.default_rng(3)
    mask = rng.random((37, 42, 29)) < 0.3
    for f in (1, 2, 3, 4):
        U, V, W = (n // f for n in mask.shape)
        ref = mask[:U * f, :V * f, :W * f].reshape(U, f, V, f, W, f).sum(axis=(1, 3, 5))
        np.testing.assert_array_equal(block_counts(mask, f), ref)


def test_coarse_settings_are_checked():
    with pytest.raises(ConfigurationError, match="coarse_factor"):
        ThresholdTipDetector(threshold=128, coarse_factor=0)
    with pytest.raises(ConfigurationError, match="coarse_factor"):
        ThresholdTipDetector(threshold=128, coarse_factor=2.5)
    with pytest.raises(ConfigurationError, match="coarse_fill"):
        ThresholdTipDetector(threshold=128, coarse_fill=1.5)


@pytest.mark.parametrize("kwargs", [
    dict(threshold="128"), dict(threshold=128, min_voxels="50"),
    dict(threshold=128, min_elongation="3"), dict(threshold=128, layers="last"),
    dict(threshold=128, remove_layers="no"), dict(threshold=128, coarse_factor="4"),
    dict(threshold=128, shadow_band=None), dict(threshold=128, border_voxels=np.nan),
])
def test_settings_of_the_wrong_kind_are_refused(kwargs):
    with pytest.raises(ConfigurationError, match="expected"):
        ThresholdTipDetector(**kwargs)
