import numpy as np
import pytest

from octreg.errors import (
    ConfigurationError,
    DegenerateFitError,
    InvalidCloudError,
    OctregError,
    TooFewPointsError,
)
from octreg.refraction import (
    OCT_BEAM,
    TotalInternalReflectionError,
    dewarp,
    local_surface,
    refract,
    snell_angle,
)

N_AIR, N_RETINA = 1.0, 1.33


def _forward(physical, plane_point, normal, beam, n_above, n_below, n_display):
    """Forward OCT model written independently of dewarp: parallel A-scans along ``beam``
    refract at the plane (n_above -> n_below, angles from eq. 3 by hand); the image of a
    point below the plane lies on the unrefracted A-scan at depth OPL / n_display."""
    b = beam / np.linalg.norm(beam)
    n = normal / np.linalg.norm(normal)
    n = n if n @ b > 0 else -n                                  # pointing down, into the tissue
    cos_i = b @ n
    sin_t = n_above / n_below * np.sqrt(1.0 - cos_i ** 2)
    tangent = b - cos_i * n
    tangent = tangent / np.linalg.norm(tangent) if np.linalg.norm(tangent) > 0 else tangent
    t = np.sqrt(1.0 - sin_t ** 2) * n + sin_t * tangent         # refracted direction
    d_phys = (physical - plane_point) @ n / (t @ n)             # along t from the plane
    entry = physical - d_phys[:, None] * t
    return entry + (d_phys * n_below / n_display)[:, None] * b


def test_snell_closed_form_cases():
    assert snell_angle(0.0, N_AIR, N_RETINA) == 0.0
    theta = np.deg2rad([5.0, 20.0, 45.0, 89.0])
    t = snell_angle(theta, N_AIR, N_RETINA)
    np.testing.assert_allclose(N_AIR * np.sin(theta), N_RETINA * np.sin(t), rtol=0, atol=1e-12)
    assert snell_angle(0.3, 1.4, 1.4) == pytest.approx(0.3, abs=1e-15)


def test_total_internal_reflection_raises():
    critical = np.arcsin(1.0 / 1.33)
    snell_angle(critical - 1e-9, N_RETINA, N_AIR)
    with pytest.raises(TotalInternalReflectionError, match="critical angle"):
        snell_angle(critical + 1e-6, N_RETINA, N_AIR)
    b = np.array([[np.sin(0.9), np.cos(0.9), 0.0]])
    with pytest.raises(TotalInternalReflectionError):
        refract(b, np.array([[0.0, -1.0, 0.0]]), N_RETINA, N_AIR)
    assert issubclass(TotalInternalReflectionError, OctregError)


def test_vector_refraction_matches_snell_angle():
    theta = 0.4
    b = np.array([[np.sin(theta), np.cos(theta), 0.0]])
    t = refract(b, np.array([[0.0, 1.0, 0.0]]), N_AIR, N_RETINA)[0]
    assert np.arctan2(t[0], t[1]) == pytest.approx(snell_angle(theta, N_AIR, N_RETINA), abs=1e-14)


def test_normal_incidence_goes_straight_and_scales_depth():
    surface = np.array([1e-3, 0.4e-3, 1e-3])
    image = surface + np.array([[0.0, 0.2e-3, 0.0], [0.0, 1.33e-3, 0.0]])
    out = dewarp(image, surface, [0.0, -1.0, 0.0], OCT_BEAM, N_AIR, N_RETINA, n_display=1.0)
    np.testing.assert_allclose(out[:, [0, 2]], image[:, [0, 2]], rtol=0, atol=1e-18)
    np.testing.assert_allclose(out[:, 1] - surface[1], [0.2e-3 / 1.33, 1e-3], rtol=1e-14)
    # a display calibrated in tissue (n_display = n_below) leaves depths as they are
    same = dewarp(image, surface, [0.0, 1.0, 0.0], OCT_BEAM, N_AIR, N_RETINA, n_display=1.33)
    np.testing.assert_allclose(same, image, rtol=0, atol=1e-18)


def test_points_above_surface_unchanged_with_air_display():
    surface = np.array([0.0, 0.5e-3, 0.0])
    above = np.array([[1e-4, 0.3e-3, 2e-4]])
    out = dewarp(above, surface, [0.2, -1.0, 0.1], OCT_BEAM, N_AIR, N_RETINA, n_display=1.0)
    np.testing.assert_allclose(out, above, rtol=0, atol=1e-18)


@pytest.mark.parametrize("seed", range(5))
def test_round_trip_forward_model_then_dewarp(seed):
    rng = np.random.default_rng(seed)
    plane_point = np.array([1.5e-3, 0.6e-3, 1.5e-3])
    normal = np.array([rng.uniform(-0.5, 0.5), -1.0, rng.uniform(-0.5, 0.5)])
    beam = np.array([rng.uniform(-0.1, 0.1), 1.0, rng.uniform(-0.1, 0.1)])
    n_display = [1.0, 1.33, 1.38][seed % 3]
    lateral = rng.uniform(0.5e-3, 2.5e-3, size=(50, 2))
    n_down = -normal / np.linalg.norm(normal)
    # physical points 10..500 um below the plane
    on_plane = np.column_stack([lateral[:, 0], np.full(50, plane_point[1]), lateral[:, 1]])
    on_plane[:, 1] -= ((on_plane - plane_point) @ n_down) / n_down[1]
    np.testing.assert_allclose((on_plane - plane_point) @ n_down, 0.0, atol=1e-18)
    physical = on_plane + rng.uniform(10e-6, 500e-6, size=(50, 1)) * n_down
    image = _forward(physical, plane_point, normal, beam, N_AIR, N_RETINA, n_display)
    back = dewarp(image, plane_point, normal, beam, N_AIR, N_RETINA, n_display)
    np.testing.assert_allclose(back, physical, rtol=0, atol=1e-12)
    assert np.abs(image - physical).max() > 1e-6              # the warp was not trivial


def test_local_surface_recovers_tilted_plane():
    u, w = np.meshgrid(np.linspace(0, 3e-3, 40), np.linspace(0, 3e-3, 40), indexing="ij")
    v = 0.8e-3 + 0.1 * u - 0.05 * w                              # V = depth, tilted plane
    surf = np.column_stack([u.ravel(), v.ravel(), w.ravel()])
    targets = np.array([[1.0e-3, 1.2e-3, 2.0e-3], [2.2e-3, 1.0e-3, 0.7e-3]])
    local = local_surface(surf, targets, k=12)
    expect_n = np.array([-0.1, 1.0, 0.05])
    expect_n = -expect_n / np.linalg.norm(expect_n)               # facing the scanner (-V)
    np.testing.assert_allclose(local.normals, np.tile(expect_n, (2, 1)), atol=1e-12)
    np.testing.assert_allclose(local.points[:, [0, 2]], targets[:, [0, 2]], atol=1e-15)
    np.testing.assert_allclose(local.points[:, 1], 0.8e-3 + 0.1 * targets[:, 0]
                               - 0.05 * targets[:, 2], atol=1e-15)
    assert local.rms.max() < 1e-15
    # dewarp with the local planes moves the targets (they are below the surface)
    out = dewarp(targets, local.points, local.normals, OCT_BEAM, N_AIR, N_RETINA, 1.0)
    assert np.all(out[:, 1] < targets[:, 1])


def test_input_errors():
    surface, normal = np.zeros(3), np.array([0.0, -1.0, 0.0])
    with pytest.raises(ConfigurationError, match="refractive index"):
        dewarp(np.ones((2, 3)), surface, normal, OCT_BEAM, 0.0, N_RETINA, 1.0)
    with pytest.raises(InvalidCloudError, match=r"\(3,\) or \(2, 3\)"):
        dewarp(np.ones((2, 3)), np.zeros((3, 3)), normal, OCT_BEAM, N_AIR, N_RETINA, 1.0)
    with pytest.raises(InvalidCloudError, match="finite"):
        dewarp(np.full((1, 3), np.nan), surface, normal, OCT_BEAM, N_AIR, N_RETINA, 1.0)
    with pytest.raises(InvalidCloudError, match="non-zero"):
        dewarp(np.ones((1, 3)), surface, np.zeros(3), OCT_BEAM, N_AIR, N_RETINA, 1.0)
    with pytest.raises(DegenerateFitError, match="parallel"):
        dewarp(np.ones((1, 3)), surface, [1.0, 0.0, 0.0], OCT_BEAM, N_AIR, N_RETINA, 1.0)
    with pytest.raises(InvalidCloudError, match="incidence"):
        snell_angle(np.nan, N_AIR, N_RETINA)
    line = np.column_stack([np.linspace(0, 1e-3, 20), np.zeros(20), np.zeros(20)])
    with pytest.raises(DegenerateFitError, match="collinear"):
        local_surface(line, np.zeros((1, 3)), k=5)
    with pytest.raises(TooFewPointsError):
        local_surface(line[:4], np.zeros((1, 3)), k=5)
    with pytest.raises(ConfigurationError, match="k: expected an integer >= 3"):
        local_surface(line, np.zeros((1, 3)), k=2)
