"""The compiled E-step kernel of nonrigid CPD (``octreg/_cpd_native.c``): that it is built where
a C compiler is, its exp2 against float64, its sums against numpy's passes and the exact
float64 E-step, its fallback for rows that underflow, its checks of bad buffers, and whole
runs against numpy's path and across thread counts."""

import shutil
import sysconfig
from pathlib import Path

import numpy as np
import pytest
from analytic import cpd_bowls

import octreg._cpd_blas as blas
import octreg._cpd_estep as estep
from octreg.cpd import cpd_nonrigid

COMPILER = shutil.which("cc") or shutil.which("gcc")
HEADERS = (Path(sysconfig.get_paths()["include"]) / "Python.h").exists()


def test_the_kernel_is_built_where_a_compiler_and_python_headers_are():
    """setup.py's extension is optional: the install goes on without a compiler. Where one is
    (and the Python headers), the build must have produced it, or the E-step is silently
    the slower numpy path."""
    if not (COMPILER and HEADERS):
        pytest.skip("no C compiler or Python headers here: the numpy path is the E-step")
    import octreg._cpd_native  # noqa: F401
    assert estep.native()


@pytest.fixture
def kernel():
    return pytest.importorskip("octreg._cpd_native")


def test_exp2_is_within_3e_7_of_float64_and_clamps_at_the_floor(kernel):
    """Over the kernel's range [-100, 1] (2^-100 is the E-step's floor) the largest relative
    error against float64 exp2 is below 3e-7, at the float32 level; arguments below -100
    give 2^-100."""
    x = np.linspace(-100.0, 1.0, 2_000_001).astype(np.float32)
    y = np.empty_like(x)
    kernel.exp2(x, y)
    exact = np.exp2(x.astype(np.float64))
    assert np.max(np.abs(y / exact - 1.0)) < 3e-7
    low = np.array([-1e6, -101.0, -100.0], np.float32)
    out = np.empty_like(low)
    kernel.exp2(low, out)
    assert np.allclose(out, 2.0 ** -100, rtol=3e-7)


@pytest.mark.parametrize("sigma", [3e-3, 1e-3, 300e-6, 80e-6])
def test_sums_agree_with_numpy_and_with_the_exact_e_step(sigma, monkeypatch):
    """p1, s1 and s2 from the compiled kernel within 3e-6 of the largest of each from the exact
    float64 E-step (which shares no code with it; float32 kernels: numpy's passes err by up
    to 1.4e-6 here) at kernels from every centroid meeting every tile (3 mm) to a few dozen
    per tile (80 µm); the same pairs as numpy's path."""
    pytest.importorskip("octreg._cpd_native")
    T, X = cpd_bowls()
    tiles = estep.make_tiles(X)
    ours = estep.expectation(T, tiles, sigma ** 2, 0.1, len(X))
    monkeypatch.setenv("EYESIM_CPD_NATIVE", "0")
    numpy_path = estep.expectation(T, tiles, sigma ** 2, 0.1, len(X))
    exact = estep.exact_expectation(T, X, sigma ** 2, 0.1)
    for a, b in ((exact.p1, ours.p1), (exact.s1, ours.s1), (exact.s2, ours.s2)):
        assert np.abs(a - b).max() < 3e-6 * np.abs(a).max()
    if ours.pairs and numpy_path.pairs:
        assert ours.pairs == numpy_path.pairs


def test_tiles_whose_rows_underflow_are_left_to_the_float64_rows():
    """Centroids 2 mm beside the target at sigma 50 µm (every float32 kernel row ~ 2^-100):
    the kernel flags the tiles and the caller's float64 rows give the exact E-step's sums."""
    pytest.importorskip("octreg._cpd_native")
    T, X = cpd_bowls()
    far = T + [0.0, 0.0, 2e-3]
    tiles = estep.make_tiles(X)
    ours = estep.expectation(far, tiles, (50e-6) ** 2, 0.0, len(X))
    exact = estep.exact_expectation(far, X, (50e-6) ** 2, 0.0)
    assert np.abs(ours.p1 - exact.p1).max() < 1e-6 * exact.p1.max()
    assert np.isclose(ours.p1.sum(), len(X), rtol=1e-6)     # every target point keeps weight 1


def test_bad_buffers_are_refused_with_what_was_expected(kernel):
    """A buffer of the wrong size, or a tile's width or column out of range, raises ValueError
    naming the buffer and the sizes; nothing is written."""
    B, n, M = 2, 8, 5
    args = dict(basis=np.zeros((B, n, 5), np.float32), shift=np.zeros((B, 5, 5)),
                g=np.zeros((5, M + 1)), cols=None, widths=np.full(B, M, np.intp))
    acc, bad = np.zeros((5, M + 1)), np.zeros(B, np.uint8)

    def call(**changes):
        a = {**args, **changes}
        kernel.batch_sums(a["basis"], a["shift"], a["g"], a["cols"], a["widths"], 0.0, 1e-18,
                          acc, bad, B, n, M + 1, changes.get("W", M))

    with pytest.raises(ValueError, match=r"basis \(B, n, 5\) float32"):
        call(basis=np.zeros((B, n, 4), np.float32))
    with pytest.raises(ValueError, match=r"shift \(B, 5, 5\) float64"):
        call(shift=np.zeros((B, 5, 5), np.float32))
    with pytest.raises(ValueError, match="width"):
        call(widths=np.array([M, M + 2], np.intp), cols=np.zeros((B, M + 1), np.intp),
             W=M + 1)
    with pytest.raises(ValueError, match="columns"):
        call(cols=np.full((B, M), M + 1, np.intp))
    assert not acc.any()


def test_a_whole_run_matches_numpys_path_and_is_the_same_with_one_or_two_threads(monkeypatch):
    """A nonrigid CPD (beta 2 mm, 20 iterations) through the compiled kernel against the same
    run through numpy's passes (the interpolation off in both, so that both evaluate the
    same pairs): within 10 nm; and bit for bit the same with one or two E-step threads."""
    pytest.importorskip("octreg._cpd_native")
    T, X = cpd_bowls()
    monkeypatch.setattr(estep.chebyshev, "plan", lambda *args: None)
    runs = {}
    for threads in (1, 2):
        monkeypatch.setattr(blas, "_THREADS", threads)
        runs[threads] = cpd_nonrigid(T, X, 300.0, 2e-3, max_iterations=20)
    assert np.array_equal(runs[1].transformed, runs[2].transformed)
    monkeypatch.setenv("EYESIM_CPD_NATIVE", "0")
    numpy_path = cpd_nonrigid(T, X, 300.0, 2e-3, max_iterations=20)
    assert np.abs(numpy_path.transformed - runs[1].transformed).max() < 10e-9
    assert numpy_path.iterations == runs[1].iterations


def test_the_environment_switch_turns_the_kernel_off(monkeypatch):
    monkeypatch.setenv("EYESIM_CPD_NATIVE", "0")
    assert not estep.native()
