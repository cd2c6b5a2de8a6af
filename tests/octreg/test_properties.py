"""Property tests over the public octreg functions (issue "Bad input ... never a traceback, a
false ok or lost data"): for any input of the right shape — NaN, inf, duplicate points, huge
offsets (1e3-1e6 m), tiny clouds (0-5 points) — a function returns finite output or raises an
``octreg.OctregError``; never another exception, never NaN (``mscan_distances``' NaN marks a
documented dropout and is checked as such).

Memory: every example runs with the address space capped at the worker's own + 2 GiB
(RLIMIT_AS, which open3d tolerates; ``conftest.capped_memory``): an unbounded allocation is a
MemoryError, i.e. a failure, not a killed worker. Bounded, reproducible run: derandomized, no
example database, a few dozen examples per function (OCTREG_PROPERTY_SCALE=k: k times
more, for a deeper search by hand).
"""

import dataclasses
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import octreg
from octreg import (
    Landmarks,
    OctregError,
    Sphere,
    SurfaceCloud,
    chamfer_distance,
    correct_curvature,
    cpd_nonrigid,
    crop_to_cylinder,
    cscan_surface,
    dewarp,
    fit_affine_lm,
    fit_sphere,
    icp_point_to_plane,
    iioct_points,
    initial_alignment,
    mfme,
    mscan_distances,
    nearest_distances,
    overlap_radius,
    register,
    snell_angle,
    target_registration_error,
)

pytestmark = pytest.mark.usefixtures("module_memory_cap")

SCALE = int(os.environ.get("OCTREG_PROPERTY_SCALE", "1"))   # > 1: a deeper search, by hand
PROPS = settings(max_examples=40 * SCALE, deadline=None, derandomize=True, database=None,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                        HealthCheck.data_too_large])
FEW = settings(PROPS, max_examples=15 * SCALE)

NAN, INF = float("nan"), float("inf")
OFFSETS = [(0.0, 0.0, 0.0), (1e3, -5e2, 2.5e2), (-1e4, 0.0, 1e4), (1e6, 1e6, -1e6)]
SPECIAL = [None, NAN, INF, -INF]


# --- inputs ------------------------------------------------------------------------------

@st.composite
def clouds(draw, min_n=0, max_n=8):
    """(n, 3) float64 clouds: mm-scale shapes (or degenerate ones), optionally 1e3-1e6 m
    away, with a duplicated row or one NaN/inf entry."""
    n = draw(st.integers(min_n, max_n))
    unit = arrays(np.float64, (n, 3), elements=st.floats(-1.0, 1.0, width=64))
    scale = draw(st.sampled_from([1e-3, 1e-2, 0.0, 1e-9, 1.0]))
    p = draw(unit) * scale + np.asarray(draw(st.sampled_from(OFFSETS)))
    if n >= 2 and draw(st.booleans()):
        p[-1] = p[0]                                                   # duplicate
    if n >= 2 and draw(st.booleans()):
        p[-2] = p[0] + draw(st.sampled_from([(5.0, 0.0, 0.0), (0.0, -50.0, 1.0)]))  # stray
    special = draw(st.sampled_from(SPECIAL))
    if n and special is not None and draw(st.booleans()):
        p[draw(st.integers(0, n - 1)), draw(st.integers(0, 2))] = special
    return p


@st.composite
def pairs(draw, min_n=0, max_n=8):
    """(a, b): independent clouds, or b a copy of a shifted by up to 50 µm, or a subset of it
    (the pairs a registration meets)."""
    a = draw(clouds(min_n, max_n))
    mode = draw(st.sampled_from(["independent", "shifted", "subset"]))
    if mode == "independent":
        return a, draw(clouds(min_n, max_n))
    if mode == "shifted":
        shift = draw(arrays(np.float64, 3, elements=st.floats(-50e-6, 50e-6)))
        return a, a + shift
    return a, a[: max(min_n, len(a) // 2)]


@st.composite
def caps(draw, min_n=0, max_n=12):
    """(points, centre, radius): a noisy spherical bowl (the retina), up to 1e6 m away."""
    n = draw(st.integers(min_n, max_n))
    radius = draw(st.sampled_from([0.012, 0.02, 1e-3, 0.05]))
    centre = np.asarray(draw(st.sampled_from(OFFSETS)))
    polar = draw(arrays(np.float64, n, elements=st.floats(0.0, 1.0))) * draw(
        st.sampled_from([0.6, 0.1, 1e-6]))
    azimuth = draw(arrays(np.float64, n, elements=st.floats(0.0, 2 * np.pi)))
    noise = draw(st.sampled_from([0.0, 1e-6, 1e-4]))
    u = np.column_stack([np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth),
                         -np.cos(polar)])
    points = centre + radius * u + noise * np.sin(np.arange(3 * n).reshape(n, 3))
    return points, centre, radius


def reals(lo=-1e6, hi=1e6):
    """Finite reals, the edges, zero, and the non-finite ones."""
    return st.one_of(st.floats(lo, hi), st.sampled_from([0.0, NAN, INF, -INF, 1e-300]))


positive = st.one_of(st.floats(1e-4, 0.1), st.sampled_from([0.0, -1.0, NAN, INF, 1e-300]))
vectors = st.one_of(clouds(1, 1).map(lambda p: p[0]),
                    st.sampled_from([(0.0, 0.0, -0.012), (0.0, 0.0, 0.0), (NAN, 0.0, 0.0)]))


def spheres():
    """(center, radius) of a Sphere, built inside the checked call (its validation counts)."""
    return st.tuples(vectors, st.one_of(st.floats(1e-3, 0.05), st.sampled_from(
        [0.0, -0.012, NAN, INF])))


INF_ALLOWED = {"condition_number"}     # RegistrationResult: inf is rank deficiency, documented


def _finite(value, where="result") -> None:
    """Assert every number in ``value`` (arrays, floats, dataclasses, tuples) is finite; a
    field named in INF_ALLOWED may be +inf, never NaN."""
    if dataclasses.is_dataclass(value):
        for f in dataclasses.fields(value):
            v = getattr(value, f.name)
            if f.name in INF_ALLOWED and v == INF:
                continue
            _finite(v, f"{where}.{f.name}")
    elif isinstance(value, (tuple, list)):
        for i, v in enumerate(value):
            _finite(v, f"{where}[{i}]")
    elif isinstance(value, (float, np.floating, np.ndarray)):
        arr = np.asarray(value)
        if arr.dtype.kind == "f":
            assert np.isfinite(arr).all(), f"{where}: non-finite output {arr!r:.300}"


def checked(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` when it returns; None when it raises an OctregError; any other
    exception propagates (and fails the test)."""
    try:
        return fn(*args, **kwargs)
    except OctregError:
        return None


def holds(fn, *args, **kwargs) -> None:
    """The property: finite output or an OctregError."""
    result = checked(fn, *args, **kwargs)
    if result is not None:
        _finite(result)


def _sphere(center, radius) -> Sphere:
    return Sphere(center=center, radius=radius, rms=0.0)


# --- seed 000 ----------------------------------------------------------------------------

@PROPS
@given(clouds(max_n=12), st.booleans())
@example(np.array([[0, 0.5, 0.5], [0, 0.5, 0.5], [0.5, 0, 0.5], [1, 0.5, 0.5], [0.5, 0.5, 0.5],
                   [0.5, 0.5, 0.5], [0.5, 0.5, 0]]) * 1e-3, True)
# found: every robust weight 0 -> inlier_rms = mean of nothing = NaN
def test_fit_sphere(points, robust):
    holds(fit_sphere, points, robust=robust)


@PROPS
@given(caps(4, 40), st.booleans())
def test_fit_sphere_on_bowls(cap, robust):
    holds(fit_sphere, cap[0], robust=robust)


@PROPS
@given(caps(1, 20), st.sampled_from([0.012, 0.02, 1e-3]), st.booleans())
def test_curvature_and_alignment_on_bowls(cap, target_radius, fit):
    """A bowl, its own sphere (true or fitted), fovea at its bottom, ONH on it: corrected,
    then aligned onto itself."""
    points, centre, radius = cap
    fovea, onh = centre - [0.0, 0.0, radius], points[-1]

    def run():
        sphere = fit_sphere(points) if fit else _sphere(centre, radius)
        moved = correct_curvature(points, sphere, target_radius, fovea)
        lm = Landmarks(fovea, onh)
        return moved, initial_alignment(points, lm, lm, sphere, sphere)
    result = checked(run)
    if result is not None:
        _finite(result)


@PROPS
@given(clouds(), spheres(), positive, vectors)
@example(np.zeros((1, 3)), ((0.0, 0.0, 0.0), 0.02), 0.01, (0.0, 0.0, -0.02))   # centre point
@example(np.ones((2, 3)), ((NAN, 0.0, 0.0), 0.02), 0.01, (0.0, 0.0, -0.02))    # NaN sphere
def test_correct_curvature(points, sphere, target_radius, fovea):
    holds(lambda: correct_curvature(points, _sphere(*sphere), target_radius, fovea))


@PROPS
@given(clouds(), vectors, vectors, vectors, vectors, spheres(), spheres())
@example(np.zeros((1, 3)), (0.0, 0.0, -0.012), (0.0, 0.0, 0.0), (0.0, 0.0, -0.012),
         (0.0, 0.0, -0.012), ((0.0, 0.0, 0.0), 0.03125), ((0.0, 0.0, -0.012), 0.03125))
# found: target fovea at its sphere centre -> NaN T (Rodrigues of a zero axis)
@example(np.array([[0.0, 0.0, -0.01]]), (0.0, 0.0, -0.012), (0.0, 0.0, -0.012),
         (0.0, 0.0, -0.012), (0.0, 0.0, -0.012), ((0.0, 0.0, 0.0), 0.012),
         ((0.0, 0.0, 0.0), 0.012))
# ONH on the fovea in both clouds: the angle about the axis was silently 0
def test_initial_alignment(points, f_src, onh_src, f_tgt, onh_tgt, s_src, s_tgt):
    holds(lambda: initial_alignment(points, Landmarks(f_src, onh_src), Landmarks(f_tgt, onh_tgt),
                                    _sphere(*s_src), _sphere(*s_tgt)))


@FEW
@given(pairs(max_n=40), st.sampled_from([None, 100e-6]), st.sampled_from(["raise", "keep"]))
@example((np.zeros((6, 3)), np.zeros((6, 3))), None, "raise")
# found: coincident points -> open3d's default normal, 0/0 in the conditioning, LinAlgError
@example((np.eye(3)[[0, 1, 2, 0, 1, 2]] * 1e-3,) * 2, None, "keep")
def test_icp_point_to_plane(clouds_pair, coarse, on_failure):
    src, tgt = clouds_pair
    holds(icp_point_to_plane, src, tgt, max_distance=20e-6, coarse_distance=coarse,
          on_failure=on_failure)


@FEW
@given(pairs(max_n=6), st.sampled_from([3e8, 1.0, 1e-30]),
       st.sampled_from([2e-6, 1e-3, 1e3]), st.sampled_from([0.0, 0.5]))
@example((np.full((4, 3), 1e6) * [1, 1, -1], np.zeros((1, 3))), 1e-30, 2e-6, 0.0)
# near the case found (printed rounded): coincident sources 1e6 m from the target
@example((np.array([[5.0, 0, 0], [0, 0, 0]]), np.array([[5.0, 0, 0], [0, 0, 0]]) + 3.55542785e-06),
         3e8, 2e-6, 0.0)
# found: float32 tile exponents overflow once sigma << the tile radius -> NaN
def test_cpd_nonrigid(clouds_pair, alpha, beta, w):
    src, tgt = clouds_pair
    holds(cpd_nonrigid, src, tgt, alpha, beta, max_iterations=20, w=w)


@PROPS
@given(pairs())
def test_mfme_and_nearest_distances(clouds_pair):
    a, b = clouds_pair
    holds(mfme, a, b)
    holds(nearest_distances, a, b)


@PROPS
@given(pairs(max_n=60),
       st.one_of(st.none(), st.just("auto"), positive),
       st.one_of(st.none(), st.tuples(reals(), reals())),
       st.one_of(st.just(octreg.metrics.COVERAGE_CELL), positive))
def test_chamfer_overlap_and_crop(clouds_pair, crop, axis, cell):
    a, b = clouds_pair
    holds(chamfer_distance, a, b, crop, axis_xy=axis, cell=cell)
    holds(overlap_radius, a, b, (0.0, 0.0) if axis is None else axis, cell)
    holds(crop_to_cylinder, a, b, "auto" if crop is None else crop, axis, cell)


@PROPS
@given(st.integers(0, 3).flatmap(lambda k: st.tuples(st.just(k), st.integers(0, 4))),
       reals(-1.0, 1.0), reals(-1.0, 1.0), reals(-1.0, 1.0), clouds(), clouds())
def test_target_registration_error(shape, angle, tx, tz, src, tgt):
    T = np.eye(4)
    with np.errstate(invalid="ignore"):
        c, s = np.cos(angle), np.sin(angle)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = [tx, 0.0, tz]
    if shape[0] == 3:
        T[3, 0] = 1.0                                  # not rigid
    holds(target_registration_error, T, src, tgt)


@FEW
@given(pairs(10, 16), st.sampled_from(["icp", "cpd"]), st.booleans())
def test_register_on_tiny_clouds(clouds_pair, method, cc):
    """Tiny (10-16 point) clouds through the whole pipeline, landmarks from the clouds."""
    src, tgt = clouds_pair

    def run():
        source = SurfaceCloud(src, Landmarks(src[0], src[1]), fiducials=src[2:4])
        target = SurfaceCloud(tgt, Landmarks(tgt[0], tgt[1]), fiducials=tgt[2:4])
        config = octreg.RegistrationConfig(method=method, curvature_correction=cc)
        return register(source, target, config)
    result = checked(run)
    if result is not None:
        _finite([result.T_target_source, result.registered, result.chamfer])


# --- iiOCT, segmentation --------------------------------------------------------------------

@PROPS
@given(clouds(), clouds(), st.integers(0, 8).flatmap(
    lambda n: arrays(np.float64, n, elements=reals(-1.0, 1.0))))
def test_iioct_points(positions, directions, distances):
    holds(iioct_points, positions, directions, distances)


volumes = st.tuples(st.integers(0, 4), st.integers(0, 4), st.integers(0, 4)).flatmap(
    lambda shape: arrays(np.float64, shape, elements=reals(-10.0, 10.0)))


@PROPS
@given(volumes, st.one_of(st.tuples(positive, positive, positive), vectors), reals(-10, 10))
def test_cscan_surface(volume, voxel_size, threshold):
    holds(cscan_surface, volume, voxel_size, threshold)


@PROPS
@given(st.tuples(st.integers(0, 4), st.integers(0, 6)).flatmap(
    lambda shape: arrays(np.float64, shape, elements=reals(-10.0, 10.0))),
       positive, reals(-10, 10), reals(-1.0, 1.0))
def test_mscan_distances_nan_only_for_dropouts(mscan, pixel_size, threshold, offset):
    d = checked(mscan_distances, mscan, pixel_size, threshold, offset)
    if d is not None:
        dropout = ~(mscan >= threshold).any(axis=1)
        assert np.array_equal(np.isnan(d), dropout)
        assert np.isfinite(d[~dropout]).all()


# --- seed 001 ----------------------------------------------------------------------------

@PROPS
@given(pairs(max_n=8), st.sampled_from(["affine", "similarity", "rigid"]))
def test_fit_affine_lm(clouds_pair, model):
    x, y = clouds_pair
    fit = checked(fit_affine_lm, x, y, model)
    if fit is not None:
        _finite([fit.A, fit.t, fit.residuals, fit.rmse])


@PROPS
@given(clouds(), vectors, vectors, st.sampled_from([(0.0, 1.0, 0.0), (1.0, 0.0, 0.0),
                                                    (0.0, 0.0, 0.0), (NAN, 1.0, 0.0)]),
       positive.map(lambda v: v * 20), positive.map(lambda v: v * 20),
       positive.map(lambda v: v * 20))
def test_dewarp(points, surface, normal, beam, n_above, n_below, n_display):
    holds(dewarp, points, surface, normal, beam, n_above, n_below, n_display)


@PROPS
@given(st.one_of(reals(-2.0, 2.0), arrays(np.float64, st.integers(0, 4),
                                          elements=reals(-2.0, 2.0))),
       positive.map(lambda v: v * 20), positive.map(lambda v: v * 20))
def test_snell_angle(theta, n1, n2):
    holds(snell_angle, theta, n1, n2)


def test_cpd_indefinite_m_step_is_a_degenerate_fit():
    """Found by hypothesis (coincident sources 1e6 m away, alpha 1e-30): rounding left the
    M-step matrix of its L^T diag(P1) L + alpha sigma^2 I indefinite, cho_factor raised
    numpy's LinAlgError. That very matrix:"""
    A = np.array([[9.99999834e-01, 4.07453576e-04], [4.07453576e-04, 1.66018444e-07]])
    with pytest.raises(octreg.DegenerateFitError, match="positive definite M-step"):
        octreg.cpd._cholesky(A, 3e-19)
