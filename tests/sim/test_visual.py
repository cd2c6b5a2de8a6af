"""The scene as a viewer draws it (``sim.visual``): geom meshes sit where MuJoCo puts the geoms,
and the body poses are MuJoCo's forward kinematics at the rig's joints."""

import mujoco
import numpy as np
import pytest

from scenarios.registration.acquire import Acquirer
from scenarios.registration.specs import resolve
from scenarios.schema import load
from scenarios.shipped import REGISTRATION_FILES
from sim.visual import body_poses, geom_meshes


@pytest.fixture(scope="module", params=["model_eye_T2_S3", "porcine_T2_S3"])
def scene(request):
    return Acquirer().scene(resolve(load(REGISTRATION_FILES / f"{request.param}.toml")))


def test_every_geom_but_the_floor_is_meshed_where_mujoco_puts_it(scene):
    model = scene.model
    rng = np.random.default_rng(1)
    q = scene.data.qpos[scene.rig.qpos_adr] + rng.normal(0, 0.01, (2, len(scene.rig.qpos_adr)))
    poses = body_poses(scene, q)
    data = mujoco.MjData(model)
    data.qpos[scene.rig.qpos_adr] = q[1]
    mujoco.mj_kinematics(model, data)
    meshes = {m.name: m for m in geom_meshes(model)}
    assert len(meshes) == model.ngeom - 1                              # the floor plane
    for g in range(model.ngeom):
        name = model.geom(g).name
        if name not in meshes:
            continue
        m = meshes[name]
        T = poses[m.body][1]
        world = m.vertices @ T[:3, :3].T + T[:3, 3]
        # in the geom's own frame the mesh fills its bounding box, as MuJoCo's aabb says
        local = (world - data.geom_xpos[g]) @ data.geom_xmat[g].reshape(3, 3)
        centre, half = model.geom_aabb[g][:3], model.geom_aabb[g][3:]
        np.testing.assert_allclose(local.max(axis=0), centre + half, atol=2e-3 * half.max() + 1e-9,
                                   err_msg=name)
        np.testing.assert_allclose(local.min(axis=0), centre - half, atol=2e-3 * half.max() + 1e-9,
                                   err_msg=name)


def test_a_mobile_eye_moves_its_bodies_with_its_pose(scene):
    q = np.tile(scene.data.qpos[scene.rig.qpos_adr], (2, 1))
    shift = np.tile(np.eye(4), (2, 1, 1))
    shift[1, :3, 3] = [1e-4, 0.0, 0.0]
    still, moved = body_poses(scene, q), body_poses(scene, q, shift @ scene.T_world_eye)
    eye = f"{scene.eye.name}/eye"
    np.testing.assert_allclose(moved[eye][1, :3, 3] - still[eye][1, :3, 3], [1e-4, 0, 0],
                               atol=1e-15)
    robot = [n for n in still if n.endswith("base")][0]
    np.testing.assert_array_equal(moved[robot], still[robot])
