import mujoco
import numpy as np
import pytest
from dm_control import mjcf

from sim.eye import model_eye, porcine, preset
from sim.eye_model import (GROUP_OPTICS, GROUP_RETINA, eye_mjcf, eye_truth, retina_mesh,
                           wire_capsules)
from sim.iioct import cast


def _no_warnings(data) -> bool:
    return all(data.warning[i].number == 0 for i in range(len(data.warning)))


@pytest.mark.parametrize("name", ["model_eye", "porcine"])
@pytest.mark.parametrize("closed_sky", [False, True])
def test_eye_compiles_and_steps_without_warnings(name, closed_sky):
    physics = mjcf.Physics.from_mjcf_model(eye_mjcf(preset(name), closed_sky))
    m, d = physics.model.ptr, physics.data.ptr
    for _ in range(500):                                       # 1 s at the 2 ms default step
        mujoco.mj_step(m, d)
    assert _no_warnings(d)
    groups = set(m.geom_group.tolist())
    assert GROUP_RETINA in groups and (GROUP_OPTICS in groups) == closed_sky


def test_retina_mesh_lies_on_the_analytic_surface():
    eye = model_eye()
    mesh = retina_mesh(eye)
    assert len(mesh.faces) < 200_000                           # MuJoCo's STL limit
    v = np.asarray(mesh.vertices)
    xy = -eye.radius * v[:, :2] / v[:, 2:3]
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), eye.radius - eye.height(xy, False),
                               atol=1e-12)


def test_rays_hit_the_wire_tops_at_the_fiducials():
    eye = model_eye()
    physics = mjcf.Physics.from_mjcf_model(eye_mjcf(eye, closed_sky=False))
    truth = eye_truth(eye)
    out = eye.directions(np.asarray(eye.fiducials_xy))              # centre -> retina
    origins = truth.fiducials - 2e-3 * out                          # 2 mm toward the centre
    dist, _, geoms = cast(physics.model.ptr, physics.data.ptr, origins, out, 5e-3)
    names = [physics.model.id2name(g, "geom") for g in geoms]
    assert all(n.startswith("wire_") for n in names)
    np.testing.assert_allclose(dist, 2e-3, atol=2e-6)               # wire top = fiducial


def test_wire_capsules_follow_the_retina():
    eye = porcine()
    caps = wire_capsules(eye)
    assert len({name.split("_")[1] for name, *_ in caps}) == len(eye.wires) == 7
    for _, fromto, radius in caps:
        for end in (fromto[:3], fromto[3:]):
            xy = -eye.radius * end[None, :2] / end[2]
            expected = eye.radius - eye.height(xy, wires=False)[0] - radius
            assert np.linalg.norm(end) == pytest.approx(expected, abs=1e-12)


def test_truth_matches_the_spec():
    for eye in (model_eye(), porcine()):
        t = eye_truth(eye)
        assert t.fiducials.shape == (len(eye.fiducials_xy), 3) and t.radius == eye.radius
        np.testing.assert_allclose(t.fovea, eye.surface(np.zeros((1, 2)))[0])
        assert np.linalg.norm(t.onh[:2]) > 3e-3
