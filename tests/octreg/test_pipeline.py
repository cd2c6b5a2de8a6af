import numpy as np
import pytest

from octreg import (
    ConfigurationError,
    ICPConfig,
    InvalidCloudError,
    Landmarks,
    RegistrationConfig,
    SurfaceCloud,
    register,
)
from sim.eye import preset
from sim.synthetic import PairSettings, make_pair

SETTINGS = PairSettings(iioct_spacing=100e-6, oct_grid=(256, 96))
# the scenario layer's schedule (docs/notes.md#icp-coarse-schedule): without CC a lone 20 µm
# stage finds too few correspondences on the model eye
COARSE = ICPConfig(coarse_distance=80e-6, normal_neighbours=10, on_failure="keep")


def _clouds(pair):
    def cloud(m):
        return SurfaceCloud(m.points, Landmarks.from_array(m.landmarks), m.fiducials)
    return cloud(pair.source), cloud(pair.target)


@pytest.fixture(scope="module", params=["model_eye", "porcine"])
def runs(request):
    pair = make_pair(preset(request.param), np.random.default_rng(7), SETTINGS)
    src, tgt = _clouds(pair)
    return pair, {cc: register(src, tgt, RegistrationConfig(curvature_correction=cc, icp=COARSE))
                  for cc in (False, True)}


def test_cc_restores_the_iioct_radius(runs):
    pair, r = runs
    on = r[True]
    assert abs(on.sphere_target.radius - pair.truth.radius) < 15e-6
    assert on.sphere_source.radius > 2 * pair.truth.radius            # flattened display
    assert abs(on.sphere_corrected.radius - on.sphere_target.radius) < 20e-6
    assert r[False].sphere_corrected is r[False].sphere_source


def test_cc_lowers_chamfer_and_fiducial_error(runs):
    pair, r = runs
    assert r[True].chamfer < 0.5 * r[False].chamfer
    assert r[True].mfme < r[False].mfme
    tre = np.linalg.norm(r[True].map_points(pair.truth.fiducials_oct)
                         - pair.truth.fiducials_world, axis=1)
    assert tre.mean() < 100e-6


def test_result_holds_every_stage(runs):
    pair, r = runs
    res = r[True]
    n = len(pair.source.points)
    for cloud in (res.raw, res.corrected, res.aligned, res.registered):
        assert cloud.shape == (n, 3)
    assert set(res.timings_s) == {"sphere_fit", "curvature_correction", "initial_alignment",
                                  "icp", "metrics"}
    np.testing.assert_allclose(res.registered, res.map_points(res.raw), atol=1e-12)
    assert res.T_target_source.shape == (4, 4) and res.icp.iterations >= 1
    np.testing.assert_allclose(res.landmarks_registered.fovea, pair.target.landmarks[0],
                               atol=100e-6)


def test_same_input_same_result():
    pair = make_pair(preset("model_eye"), np.random.default_rng(3), SETTINGS)
    again = make_pair(preset("model_eye"), np.random.default_rng(3), SETTINGS)
    np.testing.assert_array_equal(pair.source.points, again.source.points)
    a = register(*_clouds(pair))
    b = register(*_clouds(again))
    np.testing.assert_allclose(a.T_target_source, b.T_target_source, rtol=0, atol=1e-12)
    assert a.chamfer == pytest.approx(b.chamfer, rel=1e-9)


def test_surface_cloud_validates():
    with pytest.raises(InvalidCloudError, match="Landmarks"):
        SurfaceCloud(np.zeros((20, 3)), None)
    with pytest.raises(InvalidCloudError, match="at least 10"):
        SurfaceCloud(np.zeros((5, 3)), Landmarks(np.zeros(3), np.ones(3)))


def _cpd_config(alpha, beta=2e-6, cc=False):
    from octreg import CPDConfig
    return RegistrationConfig(curvature_correction=cc, method="cpd",
                              cpd=CPDConfig(alpha=alpha, beta=beta))


@pytest.fixture(scope="module")
def cpd_runs():
    """Seed 000's Fig. 8 on the analytic model eye: CPD in place of CC, alpha per µm² read
    in m^-2 (x 1e12), beta 2 µm."""
    pair = make_pair(preset("model_eye"), np.random.default_rng(7), SETTINGS)
    src, tgt = _clouds(pair)
    return pair, {a: register(src, tgt, _cpd_config(a * 1e12)) for a in (2.0, 0.00005)}


def test_cpd_method_moves_every_point_and_the_fiducials(cpd_runs):
    pair, r = cpd_runs
    res = r[0.00005]
    assert res.icp is None and res.cpd.iterations >= 1 and "cpd" in res.timings_s
    assert res.registered.shape == res.raw.shape
    np.testing.assert_allclose(res.registered, res.map_points(res.raw), atol=1e-12)
    np.testing.assert_allclose(res.fiducials_registered, res.map_points(pair.source.fiducials),
                               atol=1e-12)
    np.testing.assert_array_equal(res.T_target_source, res.T_init)
    assert len(res.nonrigid.nodes) < 0.2 * len(res.raw)           # 300 µm nodes


def test_cpd_coherence_decides_the_curvature(cpd_runs):
    """Fig. 8: alpha = 2 cannot change the curvature, a small alpha can."""
    from octreg import fit_sphere
    pair, r = cpd_runs
    stiff, loose = r[2.0], r[0.00005]
    assert fit_sphere(stiff.registered).radius > 1.8 * pair.truth.radius
    assert abs(fit_sphere(loose.registered).radius - pair.truth.radius) < 0.1 * pair.truth.radius
    assert loose.chamfer < 0.5 * stiff.chamfer


def test_unknown_method_is_refused():
    with pytest.raises(ConfigurationError, match="method: expected one of"):
        RegistrationConfig(method="bcpd")


@pytest.mark.parametrize("kwargs, match", [
    (dict(chamfer_crop=-1e-3), "crop_radius"), (dict(chamfer_crop="all"), "crop_radius"),
    (dict(curvature_correction="yes"), "curvature_correction"),
    (dict(icp=dict(max_distance=20e-6)), "ICPConfig"), (dict(cpd=None), "CPDConfig"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ConfigurationError, match=match):
        RegistrationConfig(**kwargs)


def test_register_refuses_bad_arguments():
    cloud = SurfaceCloud(np.random.default_rng(0).normal(size=(20, 3)),
                         Landmarks(np.zeros(3), np.ones(3)))
    with pytest.raises(InvalidCloudError, match="SurfaceCloud"):
        register(cloud.points, cloud)
    with pytest.raises(ConfigurationError, match="RegistrationConfig"):
        register(cloud, cloud, {"method": "icp"})
