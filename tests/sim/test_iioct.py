import numpy as np
import pytest
from dm_control import mjcf

import sim  # noqa: F401  (headless rendering backend)
from octreg import mscan_distances
from sim.errors import SimError
from sim.eye import EyeSpec
from sim.eye_model import eye_mjcf
from sim.iioct import IioctSpec, cast, record_mscan

R = 9.356e-3
BARE = EyeSpec(name="bare", radius=R, pit_depth=0.0, cup_depth=0.0, rim_height=0.0,
               vessel_height=0.0)


@pytest.fixture(scope="module")
def physics():
    return mjcf.Physics.from_mjcf_model(eye_mjcf(BARE, closed_sky=False))


def _rays(rng, n=400):
    """Tips 3–6 mm above the retina, beams tilted up to 20° from straight down."""
    xy = rng.uniform(-3e-3, 3e-3, size=(n, 2))
    z = -R + rng.uniform(3e-3, 6e-3, size=n)
    pos = np.column_stack([xy, z])
    d = np.column_stack([rng.uniform(-0.35, 0.35, size=(n, 2)), -np.ones(n)])
    return pos, d / np.linalg.norm(d, axis=1, keepdims=True)


def _sphere_distance(pos, d):
    b = np.einsum("ij,ij->i", pos, d)
    return -b + np.sqrt(b * b - (np.einsum("ij,ij->i", pos, pos) - R * R))


def test_ray_cast_matches_analytic_sphere(physics):
    pos, d = _rays(np.random.default_rng(0))
    dist, normals, geoms = cast(physics.model.ptr, physics.data.ptr, pos, d, 12.8e-3)
    assert np.abs(dist - _sphere_distance(pos, d)).max() < 1e-6
    hits = pos + dist[:, None] * d
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", normals, hits / R)), 1.0, atol=1e-3)
    assert (geoms >= 0).all()


def test_segmented_mscan_recovers_the_distance(physics):
    rng = np.random.default_rng(1)
    pos, d = _rays(rng)
    spec = IioctSpec()
    scan = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, rng, spec)
    assert scan.mscan.shape == (len(pos), 1024) and scan.mscan.dtype == np.uint8
    measured = mscan_distances(scan.mscan, spec.pixel_size, spec.threshold)
    ok = np.isfinite(measured)
    assert ok.mean() > 0.95
    err = measured[ok] - scan.truth.distance[ok]
    assert np.abs(err).max() < 0.5 * spec.pixel_size + 5 * spec.distance_noise
    assert abs(err.mean()) < 1.5e-6                                 # rounds to the pixel


def test_dropouts_beyond_range_and_at_grazing_incidence(physics):
    rng = np.random.default_rng(2)
    spec = IioctSpec()
    far = np.array([[0.0, 0.0, -R + 15e-3]])                        # beyond 12.8 mm
    graze = np.array([[0.0, 0.0, -R + 0.3e-3]])
    graze_dir = np.array([[1.0, 0.0, -0.05]])
    for pos, d in ((far, np.array([[0.0, 0.0, -1.0]])), (graze, graze_dir)):
        scan = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, rng, spec)
        assert np.isnan(mscan_distances(scan.mscan, spec.pixel_size, spec.threshold)).all()


def test_medium_mismatch_scales_the_distance(physics):
    pos = np.array([[0.0, 0.0, -R + 5e-3]])
    d = np.array([[0.0, 0.0, -1.0]])
    spec = IioctSpec(distance_noise=0.0, noise_floor=0.0, medium_index=1.0, assumed_index=1.336)
    scan = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, np.random.default_rng(0),
                        spec)
    measured = mscan_distances(scan.mscan, spec.pixel_size, spec.threshold)[0]
    assert measured == pytest.approx(5e-3 / 1.336, abs=spec.pixel_size)


def test_same_seed_same_mscan(physics):
    pos, d = _rays(np.random.default_rng(3), n=50)
    a = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, np.random.default_rng(9))
    b = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, np.random.default_rng(9))
    c = record_mscan(physics.model.ptr, physics.data.ptr, pos, d, np.random.default_rng(10))
    np.testing.assert_array_equal(a.mscan, b.mscan)
    assert not np.array_equal(a.mscan, c.mscan)


def test_bad_poses_raise(physics):
    m, dt = physics.model.ptr, physics.data.ptr
    rng = np.random.default_rng(0)
    with pytest.raises(SimError, match="expected positions"):
        record_mscan(m, dt, np.zeros((3, 2)), np.ones((3, 2)), rng)
    with pytest.raises(SimError, match="non-zero"):
        record_mscan(m, dt, np.zeros((1, 3)), np.zeros((1, 3)), rng)
