"""Automatic fovea / ONH detection (octreg.auto_landmarks) on clouds of the sim.eye presets.

Clouds are built in the eye frame (a bowl opening toward +z, fovea at (0, 0, -R)) with
``EyeSpec.surface``: iiOCT-like grids and paths with noise, OCT-like clouds flattened onto a
larger sphere (heights kept) or from the fan-scan display of ``sim.synthetic``, and rigidly
moved copies. Bounds: the largest error measured over seeds 0-9 (0-4 for the fan-scan pairs),
given beside each as "max fovea / ONH", with a margin.
"""

import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from octreg import ConfigurationError, InvalidCloudError, TooFewPointsError, detect_landmarks
from octreg.auto_landmarks import detect
from octreg.errors import LandmarkNotFoundError, OctregError
from sim.eye import EyeSpec, model_eye, porcine
from sim.synthetic import PairSettings, make_pair
from sim.trajectories import pattern

UM = 1e-6


def _grid(half: float, spacing: float) -> np.ndarray:
    """(N, 2) square grid over [-half, half]^2 at ``spacing`` [m]."""
    g = np.arange(-half, half + 1e-12, spacing)
    return np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2)


def _truth(eye: EyeSpec) -> np.ndarray:
    """(2, 3) true fovea (porcine: the central wire's top at its middle) and ONH [m]."""
    return eye.surface(eye.landmarks_xy())


def _noisy(eye: EyeSpec, xy: np.ndarray, noise: float, rng) -> np.ndarray:
    """Retina points (N, 3) [m] at tangent xy with isotropic Gaussian noise [m]."""
    return eye.surface(xy) + rng.normal(scale=noise, size=(len(xy), 3))


def _flattened(points: np.ndarray, radius: float, apparent: float) -> np.ndarray:
    """Eye-frame points (N, 3) mapped onto a sphere of radius ``apparent`` [m] keeping their
    arc length from the fovea's axis and their radial height: an OCT display's flattening."""
    r = np.linalg.norm(points, axis=1)
    theta = np.arccos(np.clip(-points[:, 2] / r, -1.0, 1.0)) * radius / apparent
    phi = np.arctan2(points[:, 1], points[:, 0])
    rr = apparent + r - radius
    return np.column_stack([rr * np.sin(theta) * np.cos(phi), rr * np.sin(theta) * np.sin(phi),
                            -rr * np.cos(theta)])


def _oct_like(eye: EyeSpec, rng, apparent: float, half: float = 6.25e-3):
    """(points, truth): a 12.5 mm OCT-like grid (40 x 80 µm, B-scans the coarse axis) flattened
    to ``apparent`` [m], 5 µm noise and 0.5 % speckle outliers of up to ±300 µm."""
    gu, gw = np.arange(-half, half, 40e-6), np.arange(-half, half, 80e-6)
    xy = np.stack(np.meshgrid(gu, gw, indexing="ij"), axis=-1).reshape(-1, 2)
    p = _noisy(eye, xy, 5 * UM, rng)
    bad = rng.random(len(p)) < 0.005
    p[bad] += rng.uniform(-300, 300, (bad.sum(), 1)) * UM * p[bad] / np.linalg.norm(p[bad], axis=1,
                                                                                      keepdims=True)
    return _flattened(p, eye.radius, apparent), _flattened(_truth(eye), eye.radius, apparent)


def _moved(points: np.ndarray, rng) -> tuple[np.ndarray, np.ndarray]:
    """(points in a random rigid frame, the map (R, t))."""
    R = Rotation.random(random_state=rng).as_matrix()
    t = rng.uniform(-0.05, 0.05, 3)
    return points @ R.T + t, (R, t)


def _errors(points, truth, fovea="pit") -> np.ndarray:
    """(fovea, ONH) detection errors [µm]."""
    found = detect_landmarks(points, fovea).as_array()
    return np.linalg.norm(found - truth, axis=1) / UM


# ---- model eye (foveal pit) ----------------------------------------------------------------

def test_exact_dense_grid():
    eye = model_eye()
    err = _errors(eye.surface(_grid(5e-3, 50e-6)), _truth(eye))
    assert err[0] < 5 and err[1] < 30                                   # max 0 / 12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_noisy_dense_grid_in_a_random_frame(seed):
    rng = np.random.default_rng(seed)
    eye = model_eye()
    p, (R, t) = _moved(_noisy(eye, _grid(5e-3, 50e-6), 15 * UM, rng), rng)
    err = _errors(p, _truth(eye) @ R.T + t)
    assert err[0] < 50 and err[1] < 50                                  # max 36 / 22


@pytest.mark.parametrize("seed", [0, 1])
def test_flattened_oct_with_speckle_outliers(seed):
    rng = np.random.default_rng(seed)
    p, truth = _oct_like(model_eye(), rng, apparent=20e-3)
    p, (R, t) = _moved(p, rng)
    err = _errors(p, truth @ R.T + t)
    assert err[0] < 40 and err[1] < 50                                  # max 28 / 24


@pytest.mark.parametrize("name", ["T1", "T2"])
def test_sparse_300_um_paths(name):
    """Seed 000's S3 spacing: ~20 points on the pit; 15 µm noise on each axis dominates."""
    rng = np.random.default_rng(3)
    eye = model_eye()
    p = _noisy(eye, pattern(name, 300e-6, eye.onh).xy, 15 * UM, rng)
    err = _errors(p, _truth(eye))
    assert err[0] < 150 and err[1] < 100                        # max T1 111 / 59, T2 74 / 45


def test_fan_scan_oct_display():
    """sim.synthetic's fan-scan OCT display (flattened to ~21 mm) and its iiOCT grid."""
    pair = make_pair(model_eye(), np.random.default_rng(0), PairSettings(oct_grid=(512, 128)))
    assert np.all(_errors(pair.source.points, pair.truth.landmarks_oct) < [10, 20])   # 0 / 6
    assert np.all(_errors(pair.target.points, pair.truth.landmarks_world) < [45, 40])  # 30 / 22


def test_onh_told_by_shape_not_by_place():
    """With the ONH moved to the other side (and the vessels with it), the cup is still the
    ONH: deeper, with a rim; the pit has none."""
    eye = EyeSpec(name="swapped", radius=9.356e-3, onh=(-3.5e-3, -1.5e-3),
                  vessel_angles_deg=(-30.0, -10.0, 10.0, 30.0))
    res = detect(_noisy(eye, _grid(5e-3, 50e-6), 10 * UM, np.random.default_rng(0)))
    err = np.linalg.norm(res.landmarks.as_array() - _truth(eye), axis=1) / UM
    assert err[0] < 40 and err[1] < 40                                  # max 26 / 23
    cup, pit = res.depressions[:2]
    assert 300 * UM < cup.depth < 420 * UM and cup.rim > 30 * UM
    assert 120 * UM < pit.depth < 180 * UM and pit.rim < 15 * UM


# ---- porcine eye (central wire) ------------------------------------------------------------

@pytest.mark.parametrize("seed", [0, 1])
def test_porcine_central_wire_and_onh(seed):
    rng = np.random.default_rng(seed)
    eye = porcine()
    p, (R, t) = _moved(_noisy(eye, _grid(5e-3, 50e-6), 15 * UM, rng), rng)
    res = detect(p, fovea="wire")
    err = np.linalg.norm(res.landmarks.as_array() - (_truth(eye) @ R.T + t), axis=1) / UM
    assert err[0] < 50 and err[1] < 70                                  # max 31 / 46
    assert len(res.wires) >= 6                  # seven wires; one may touch the ONH's rim


def test_porcine_flattened_oct():
    p, truth = _oct_like(porcine(), np.random.default_rng(2), apparent=29e-3, half=8e-3)
    err = _errors(p, truth, fovea="wire")
    assert err[0] < 30 and err[1] < 40                                  # max 19 / 22


def test_porcine_fan_scan_oct_display():
    pair = make_pair(porcine(), np.random.default_rng(0), PairSettings(oct_grid=(512, 128)))
    assert np.all(_errors(pair.source.points, pair.truth.landmarks_oct, "wire") < [30, 20])
    assert np.all(_errors(pair.target.points, pair.truth.landmarks_world, "wire") < [45, 60])
    # max 19 / 9 (OCT), 30 / 39 (iiOCT)


# ---- errors, determinism, speed ------------------------------------------------------------

def test_featureless_cap_is_a_clear_error():
    flat = EyeSpec(name="flat", radius=10e-3, pit_depth=0.0, cup_depth=0.0, rim_height=0.0,
                   vessel_height=0.0)
    p = _noisy(flat, _grid(5e-3, 100e-6), 10 * UM, np.random.default_rng(0))
    with pytest.raises(LandmarkNotFoundError, match="expected an ONH cup and a foveal pit"):
        detect_landmarks(p)
    with pytest.raises(LandmarkNotFoundError, match="expected an ONH cup >= 50 µm"):
        detect_landmarks(p, fovea="wire")


def test_a_cup_without_a_pit_is_a_clear_error():
    eye = EyeSpec(name="no pit", radius=9.356e-3, pit_depth=0.0)
    with pytest.raises(LandmarkNotFoundError, match=r"found depths \[3\d\d\]"):
        detect_landmarks(eye.surface(_grid(5e-3, 100e-6)))


def test_no_wire_is_a_clear_error():
    with pytest.raises(LandmarkNotFoundError, match="expected a raised line"):
        detect_landmarks(model_eye().surface(_grid(5e-3, 100e-6)), fovea="wire")   # 50 µm wires


def test_bad_input():
    p = model_eye().surface(_grid(5e-3, 100e-6))
    with pytest.raises(TooFewPointsError):
        detect_landmarks(p[:50])
    with pytest.raises(InvalidCloudError):
        detect_landmarks(p[:, :2])
    with pytest.raises(InvalidCloudError):
        detect_landmarks(np.where(np.arange(len(p))[:, None] == 7, np.nan, p))
    with pytest.raises(ConfigurationError, match="fovea"):
        detect_landmarks(p, fovea="nose")
    with pytest.raises(InvalidCloudError, match="sphere"):
        detect_landmarks(p, sphere="a ball")
    assert issubclass(LandmarkNotFoundError, OctregError)


def test_deterministic_and_accepts_a_given_sphere():
    p = _noisy(model_eye(), _grid(5e-3, 100e-6), 15 * UM, np.random.default_rng(4))
    a, b = detect(p), detect(p.copy())
    assert np.array_equal(a.landmarks.as_array(), b.landmarks.as_array())
    c = detect(p, sphere=a.sphere)
    assert np.array_equal(a.landmarks.as_array(), c.landmarks.as_array())


def test_fast_on_60000_points():
    p = _noisy(model_eye(), _grid(6e-3, 49e-6), 10 * UM, np.random.default_rng(0))
    assert 55_000 < len(p) < 65_000
    best = min(_timed(detect_landmarks, p) for _ in range(3))
    assert best < 1.0         # ~0.15 s on an idle core; the bound leaves room for a busy machine


def _timed(f, *args) -> float:
    t = time.perf_counter()
    f(*args)
    return time.perf_counter() - t


@pytest.mark.slow
def test_on_a_simulated_run():
    """A shipped scenario end to end (ideal world, ~15 s): the detected foveae agree with the
    annotator's picks the pipeline used (measured 37 µm OCT, 15 µm iiOCT en face)."""
    from scenarios.overrides import with_value
    from scenarios.registration.runner import run
    from scenarios.schema import load
    from scenarios.shipped import REGISTRATION_FILES

    scenario = with_value(load(REGISTRATION_FILES / "model_eye_T1_S1.toml"), "world", "ideal")
    out = run(scenario)
    oct_fovea = detect_landmarks(out.result.raw).fovea
    assert np.linalg.norm(oct_fovea - out.result.curvature_map.fovea) < 100 * UM
    assert np.linalg.norm(detect_landmarks(out.target_points).fovea[:2] - out.crop_axis) \
        < 60 * UM
