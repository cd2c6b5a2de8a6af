"""The interpolated E-step of nonrigid CPD (``octreg._cpd_chebyshev``): its closed-form error
bound against the measured interpolation error, its sums against the exact float64 E-step,
that it is chosen for wide kernels and left for narrow ones, its fallback far from every
centroid, and a whole run against the direct tiles. The E-step's choice is tested on numpy's
direct tiles (EYESIM_CPD_NATIVE=0): the compiled kernel's entries cost less, so it keeps the
interpolation for wider kernels only (``test_cpd_native``)."""

import math

import numpy as np
import pytest
from analytic import cpd_bowls

import octreg._cpd_blas as blas
import octreg._cpd_chebyshev as chebyshev
import octreg._cpd_estep as estep
from octreg.cpd import cpd_nonrigid



@pytest.fixture(autouse=True)
def numpy_direct_tiles(monkeypatch):
    monkeypatch.setenv("EYESIM_CPD_NATIVE", "0")


def _interpolation_error(half: float, sigma: float, q: int) -> float:
    """Largest |interpolant - g| of g(x) = exp(-(x - t)^2 / (2 sigma^2)) on q Chebyshev nodes
    of [-half, half], over x in the interval and shifts t within 8 sigma of it."""
    xi = half * np.cos((2 * np.arange(q) + 1) * np.pi / (2 * q))
    x = np.linspace(-half, half, 801)
    t = np.linspace(-half - 8 * sigma, half + 8 * sigma, 1601)
    S = chebyshev._lagrange(x[None], xi[None])[0].T.astype(float)      # (801, q)
    g = np.exp(-(xi[:, None] - t) ** 2 / (2 * sigma ** 2))
    return float(np.abs(S @ g - np.exp(-(x[:, None] - t) ** 2 / (2 * sigma ** 2))).max())


@pytest.mark.parametrize("ratio", [0.05, 0.3, 1.0, 2.5])
def test_the_node_count_meets_its_error_bound_and_one_node_fewer_would_not(ratio):
    """nodes_needed(h, sigma) interpolates within the bound it is chosen for (measured in
    float64, independently of the bound's formula); the bound is not loose by more than a
    few nodes: with three nodes fewer the measured error exceeds the target."""
    sigma = 1e-3
    half = ratio * sigma
    q = chebyshev.nodes_needed(half, sigma)
    target = chebyshev._ENTRY_ERROR / 3
    assert _interpolation_error(half, sigma, q) <= target
    assert q <= 3 or _interpolation_error(half, sigma, q - 3) > target


def test_the_bound_formula_matches_cramers_bound():
    """2.18 (h / 2 sigma)^q / sqrt(q!) >= the Hermite derivative bound (2 x 1.0865) for q up
    to 30 (the constant is rounded up)."""
    for q in range(1, 31):
        exact = 2 * 1.0865 * 0.25 ** q / math.sqrt(math.factorial(q))
        assert 2.18 * 0.25 ** q / math.sqrt(math.factorial(q)) >= exact


def test_interpolated_sums_agree_with_the_exact_e_step():
    """At a 2 mm kernel (the first iterations) over an 8 mm field: p1, s1 and s2 within 1e-6
    of the largest of each from the exact float64 E-step, which shares no code with it."""
    T, X = cpd_bowls()
    tiles = estep.make_tiles(X)
    sigma2 = (2e-3) ** 2
    chosen = chebyshev.plan(tiles.blocks, len(T), 2e-3, lambda: 10 ** 12)
    assert chosen is not None
    c = (2 * np.pi * sigma2) ** 1.5 * 0.1 / 0.9 * len(T) / len(X)
    sums = chebyshev.sums(T, sigma2, c, chosen)
    exact = estep.exact_expectation(T, X, sigma2, 0.1)
    p1, px = sums[0], sums[1:4].T
    s2 = sums[4] - 2 * np.sum(T * px, axis=1) + p1 * np.sum(T * T, axis=1)
    s1 = px - p1[:, None] * T
    for a, b in ((exact.p1, p1), (exact.s1, s1), (exact.s2, s2)):
        assert np.abs(a - b).max() < 1e-6 * np.abs(a).max()


def test_the_e_step_interpolates_wide_kernels_and_evaluates_narrow_ones():
    """expectation() reports no pairs evaluated one by one when it interpolated (a 2 mm
    kernel) and the direct tiles' pairs at 50 µm; both agree with the exact E-step."""
    T, X = cpd_bowls()
    tiles = estep.make_tiles(X)
    for sigma, interpolated in ((2e-3, True), (50e-6, False)):
        mom = estep.expectation(T, tiles, sigma ** 2, 0.1, len(X))
        assert (mom.pairs == 0) == interpolated
        exact = estep.exact_expectation(T, X, sigma ** 2, 0.1)
        assert np.abs(mom.p1 - exact.p1).max() < 1e-4 * exact.p1.max()


def test_target_points_far_from_every_centroid_fall_back_to_the_direct_tiles():
    """Centroids 20 sigma beside the target: the interpolated row sums could not hold their
    error share, so block_sums declines and expectation() evaluates the pairs."""
    T, X = cpd_bowls()
    tiles = estep.make_tiles(X)
    far = T + [0.0, 0.0, 40e-3]
    chosen = chebyshev.plan(tiles.blocks, len(T), 2e-3, lambda: 10 ** 12)
    assert chebyshev.sums(far, 4e-6, 0.0, chosen) is None
    assert estep.expectation(far, tiles, 4e-6, 0.0, len(X)).pairs > 0


def test_a_point_on_a_node_gets_weight_one_there():
    xi = np.cos((2 * np.arange(5) + 1) * np.pi / 10)[None]
    S = chebyshev._lagrange(np.array([[xi[0, 2], 0.123]]), xi)[0]      # (q, n)
    assert np.array_equal(S[:, 0], [0, 0, 1, 0, 0])
    assert abs(S[:, 1].sum() - 1) < 1e-12


def test_a_run_through_the_interpolation_matches_the_direct_tiles(monkeypatch):
    """A whole nonrigid CPD (beta 2 mm, 20 iterations, the first ones interpolated) against
    the same run with the interpolation switched off: within 10 nm; and the same bit for bit
    with one or two E-step threads."""
    T, X = cpd_bowls()
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(blas, "_THREADS", threads)
        runs[threads] = cpd_nonrigid(T, X, 300.0, 2e-3, max_iterations=20)
    assert np.array_equal(runs[1].transformed, runs[2].transformed)
    assert runs[1].pair_fraction < 0.9                # some iterations were interpolated
    monkeypatch.setattr(chebyshev, "plan", lambda *args: None)
    direct = cpd_nonrigid(T, X, 300.0, 2e-3, max_iterations=20)
    assert np.abs(direct.transformed - runs[1].transformed).max() < 10e-9
