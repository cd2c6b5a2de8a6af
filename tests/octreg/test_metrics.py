import numpy as np
import pytest
from analytic import apply, grid_xy, rigid

from octreg import (
    ConfigurationError,
    InvalidCloudError,
    TooFewPointsError,
    chamfer_distance,
    crop_to_cylinder,
    mfme,
    nearest_distances,
    overlap_radius,
    target_registration_error,
)
from octreg.metrics import coverage_radius


def test_mfme_by_hand():
    a = [[0, 0, 0], [1, 0, 0]]
    b = [[3, 4, 0], [1, 0, 1]]
    assert mfme(a, b) == pytest.approx((5 + 1) / 2)


def test_chamfer_by_hand():
    a = np.array([[0.0, 0, 0], [1, 0, 0]])
    b = np.array([[0.0, 0, 1]])
    expected = 0.5 * (1 + np.sqrt(2)) / 2 + 0.5 * 1.0          # eq. 8
    assert chamfer_distance(a, b) == pytest.approx(expected)
    assert chamfer_distance(b, a) == pytest.approx(expected)    # symmetric


def test_chamfer_of_identical_clouds_is_zero():
    p = np.random.default_rng(0).normal(size=(50, 3))
    assert chamfer_distance(p, p) == 0.0


def _planes():
    """a: 10 x 10 grid plane; b: the same grid restricted to a 6 x 6 square, 10 µm above."""
    a = np.column_stack([grid_xy(5.0, 41), np.zeros(41 * 41)])
    b = a[(np.abs(a[:, 0]) <= 3.0) & (np.abs(a[:, 1]) <= 3.0)] + [0, 0, 1e-5]
    return a, b


def test_crop_removes_the_regions_covered_by_one_cloud_only():
    a, b = _planes()
    assert chamfer_distance(a, b) > 0.3                         # a's margin counts as error
    assert chamfer_distance(a, b, crop_radius="auto", cell=0.5) == pytest.approx(1e-5)


def test_auto_radius_is_the_largest_common_coverage():
    a, b = _planes()
    axis = np.zeros(2)
    assert coverage_radius(a, axis, cell=0.25) == pytest.approx(5.0, abs=0.25)
    assert overlap_radius(a, b, axis, cell=0.25) == pytest.approx(3.0, abs=0.25)
    ca, cb = crop_to_cylinder(a, b, "auto", axis, cell=0.25)
    r = overlap_radius(a, b, axis, cell=0.25)
    assert np.linalg.norm(ca[:, :2], axis=1).max() <= r
    assert np.linalg.norm(cb[:, :2], axis=1).max() <= r
    assert len(ca) == len(cb)                                   # same grid inside the disc


def test_sparse_spiral_does_not_count_as_coverage():
    grid = np.column_stack([grid_xy(2.5e-3, 51), np.zeros(51 * 51)])          # 5 x 5 mm
    t = np.linspace(0, 10 * np.pi, 4000)
    spiral = np.column_stack([5e-3 * t / t[-1] * np.cos(t), 5e-3 * t / t[-1] * np.sin(t),
                              np.zeros_like(t)])                               # coils 1 mm apart
    r = coverage_radius(np.vstack([grid, spiral]), np.zeros(2))
    assert 2.0e-3 <= r <= 2.75e-3                                             # the grid, not 5 mm


def test_crop_with_a_given_radius_and_axis():
    a, b = _planes()
    ca, cb = crop_to_cylinder(a, b, 1.0, axis_xy=[1.0, 1.0])
    assert np.linalg.norm(ca[:, :2] - 1.0, axis=1).max() <= 1.0
    assert len(ca) == len(cb) > 0


def test_tre_of_a_known_transform():
    p = np.random.default_rng(1).normal(size=(5, 3))
    T = rigid([0, 0, 0.1], [1e-3, 0, 0])
    np.testing.assert_allclose(target_registration_error(T, p, apply(T, p)), 0.0, atol=1e-15)
    shifted = apply(T, p) + [0, 3e-6, 4e-6]
    np.testing.assert_allclose(target_registration_error(T, p, shifted), 5e-6)
    np.testing.assert_allclose(target_registration_error(T_target_source=T, true_src=p,
                                                         true_tgt=shifted), 5e-6)


def test_nearest_distances():
    d = nearest_distances([[0, 0, 0], [0, 0, 2]], [[0, 0, 0.5]])
    np.testing.assert_allclose(d, [0.5, 1.5])


def test_metric_errors():
    with pytest.raises(InvalidCloudError, match="same number"):
        mfme(np.zeros((3, 3)), np.zeros((2, 3)))
    with pytest.raises(TooFewPointsError):
        chamfer_distance(np.zeros((0, 3)), np.zeros((4, 3)))
    with pytest.raises(InvalidCloudError, match="finite"):
        chamfer_distance([[np.nan, 0, 0]], np.zeros((4, 3)))
    with pytest.raises(InvalidCloudError, match="do not overlap"):
        chamfer_distance(np.zeros((4, 3)), np.ones((4, 3)), crop_radius="auto")
    with pytest.raises(TooFewPointsError, match="within"):
        crop_to_cylinder(np.zeros((4, 3)), np.ones((4, 3)), 0.1, axis_xy=[5.0, 5.0])
    with pytest.raises(ConfigurationError, match="crop_radius"):
        crop_to_cylinder(np.zeros((4, 3)), np.zeros((4, 3)), -1.0, axis_xy=[0.0, 0.0])
    with pytest.raises(InvalidCloudError, match="matching"):
        target_registration_error(np.eye(4), np.zeros((2, 3)), np.zeros((3, 3)))
    with pytest.raises(InvalidCloudError, match="T_target_source: expected a finite 4x4"):
        target_registration_error(np.eye(3), np.zeros((2, 3)), np.zeros((2, 3)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(crop_radius="1e-3"), "crop_radius"), (dict(crop_radius=np.nan), "crop_radius"),
    (dict(crop_radius=0.0), "crop_radius"), (dict(crop_radius=1e-3, axis_xy="centre"), "axis_xy"),
    (dict(crop_radius="auto", cell=0.0), "cell"), (dict(crop_radius="auto", cell="1"), "cell"),
])
def test_bad_crop_settings_raise(kwargs, match):
    a, b = _planes()
    with pytest.raises(ConfigurationError, match=match):
        chamfer_distance(a, b, **kwargs)


# --- bounded memory and work whatever the cloud or the cell (issue "Bad input") ------------

def _coverage_reference(points, axis_xy, cell):
    """The coverage radius on the whole grid out to the farthest point (the original
    algorithm): an independent reference for clouds small enough to afford it."""
    idx = np.floor((points[:, :2] - axis_xy) / cell + 0.5).astype(np.int64)
    reach = int(np.abs(idx).max()) + 1
    occupied = np.zeros((2 * reach + 1, 2 * reach + 1), dtype=bool)
    occupied[idx[:, 0] + reach, idx[:, 1] + reach] = True
    i, j = np.nonzero(~occupied)
    centre = np.column_stack([i - reach, j - reach]) * cell
    nearest = np.clip(np.abs(centre) - 0.5 * cell, 0.0, None)
    return float(max(np.linalg.norm(nearest, axis=1).min() - 0.5 * cell, 0.0))


def _scattered(n, seed, stray=None):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3e-3, 3e-3, (n, 3))
    p[:, 2] = 0.0
    if stray is not None:
        p[0] = stray
    return p


@pytest.mark.parametrize("seed", range(40))
def test_coverage_radius_bit_identical_to_the_whole_grid(seed):
    """The capped grid gives the whole grid's radius bit for bit, capped or not (a stray point
    30-50 mm out caps it)."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 300))
    p = rng.normal(0.0, rng.uniform(1e-4, 4e-3), (n, 3))
    if seed % 2:
        p[0, :2] = rng.uniform(30e-3, 50e-3, 2)
    axis, cell = rng.uniform(-1e-3, 1e-3, 2), float(rng.uniform(5e-5, 2e-3))
    assert coverage_radius(p, axis, cell) == _coverage_reference(p, axis, cell)


def test_chamfer_auto_with_a_point_5m_away_stays_within_memory(memory_cap):
    """A stray point 5 m out sized the dense grid by it: > 24 GB, the process killed."""
    a, b = _scattered(2000, 1), _scattered(2000, 2)
    clean = chamfer_distance(a, b, "auto", axis_xy=(0.0, 0.0))
    b_stray = np.vstack([b, [[5.0, 0.0, 0.0]]])
    assert chamfer_distance(a, b_stray, "auto", axis_xy=(0.0, 0.0)) == clean


@pytest.mark.parametrize("cell", [1e-7, 1e-30, 5e-324])
def test_tiny_cell_is_bounded_and_leaves_no_coverage(memory_cap, cell):
    """cell = 1e-7 m needed 10^9 cells (> 30 s); now at most ~2 N cells: no cell that small
    is covered, so the auto crop is refused with the library's error."""
    a = _scattered(2000, 3)
    assert coverage_radius(a, np.zeros(2), cell) == 0.0
    with pytest.raises(InvalidCloudError, match="overlap radius 0"):
        chamfer_distance(a, a, "auto", axis_xy=(0.0, 0.0), cell=cell)


@pytest.mark.parametrize("crop", [None, 1e-3, "auto"])
@pytest.mark.parametrize("cell", [0, 0.0, -1e-3, float("nan"), float("inf"), "0.5e-3", None])
def test_bad_cell_is_a_configuration_error_with_or_without_the_crop(crop, cell):
    a = _scattered(50, 4)
    with pytest.raises(ConfigurationError, match="cell: expected a finite cell side > 0"):
        chamfer_distance(a, a, crop, axis_xy=(0.0, 0.0), cell=cell)
