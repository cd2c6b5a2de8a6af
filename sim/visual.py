"""The scene as a viewer draws it: every geom of the compiled model (the floor plane aside) as a
triangle mesh in its body's frame, and the bodies' world poses along a driven path, so a
recording can show the robot, the instrument and the eye moving as they did.

Primitives are meshed by trimesh; mesh geoms come from MuJoCo's own compiled vertices. The
poses are MuJoCo's forward kinematics at the rig's true joint positions of each sample; a
mobile eye's bodies follow its recorded pose (``TipTrack.eye_poses``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from .errors import ConfigurationError

G = mujoco.mjtGeom
_SKIPPED = (int(G.mjGEOM_PLANE), int(G.mjGEOM_HFIELD))


@dataclass(frozen=True)
class GeomMesh:
    """One geom: its body's name, its own name (or geom_<id>), vertices (V, 3) [m] in the body
    frame, faces (F, 3), rgba (4,) in [0, 1]."""

    body: str
    name: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: np.ndarray


def geom_meshes(model: mujoco.MjModel) -> list[GeomMesh]:
    """Every drawable geom of ``model`` as a mesh in its body's frame."""
    out = []
    for g in range(model.ngeom):
        if int(model.geom_type[g]) in _SKIPPED:
            continue
        mesh = _local_mesh(model, g)
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, model.geom_quat[g])
        vertices = mesh.vertices @ R.reshape(3, 3).T + model.geom_pos[g]
        out.append(GeomMesh(model.body(model.geom_bodyid[g]).name,
                            model.geom(g).name or f"geom_{g}", vertices,
                            np.asarray(mesh.faces), model.geom_rgba[g].copy()))
    return out


def _local_mesh(model: mujoco.MjModel, g: int) -> trimesh.Trimesh:
    """The geom's surface in its own frame."""
    kind, size = int(model.geom_type[g]), model.geom_size[g]
    if kind == G.mjGEOM_MESH:
        m = model.geom_dataid[g]
        v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
        f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
        return trimesh.Trimesh(model.mesh_vert[v0:v0 + nv], model.mesh_face[f0:f0 + nf],
                               process=False)
    if kind == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * size)
    if kind == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=size[0], height=2 * size[1], sections=24)
    if kind == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * size[1], radius=size[0], count=[12, 12])
    if kind in (G.mjGEOM_SPHERE, G.mjGEOM_ELLIPSOID):
        sphere = trimesh.creation.icosphere(subdivisions=2)
        scale = size if kind == G.mjGEOM_ELLIPSOID else np.full(3, size[0])
        return trimesh.Trimesh(sphere.vertices * scale, sphere.faces, process=False)
    raise ConfigurationError(f"geom {model.geom(g).name!r}: no mesh for geom type {kind}")


def body_poses(scene, joint_positions: np.ndarray, eye_poses: np.ndarray | None = None,
               ) -> dict[str, np.ndarray]:
    """Body name -> (T, 4, 4) T_world_body at each sample of the rig's joint positions (T, n);
    the eye's bodies at rest, or moved with ``eye_poses`` (T, 4, 4) T_world_eye."""
    model, data = scene.model, mujoco.MjData(scene.model)
    q = np.asarray(joint_positions, dtype=float)
    poses = np.empty((len(q), model.nbody, 4, 4))
    for t, qt in enumerate(q):
        data.qpos[scene.rig.qpos_adr] = qt
        mujoco.mj_kinematics(model, data)
        poses[t] = _poses(data)
    names = [model.body(b).name for b in range(model.nbody)]
    if eye_poses is not None:
        moved = np.asarray(eye_poses) @ np.linalg.inv(scene.T_world_eye)        # (T, 4, 4)
        for b, name in enumerate(names):
            if name.startswith(f"{scene.eye.name}/"):
                poses[:, b] = moved @ poses[:, b]
    return {name: poses[:, b] for b, name in enumerate(names)}


def _poses(data: mujoco.MjData) -> np.ndarray:
    """(nbody, 4, 4) T_world_body of the current kinematics."""
    T = np.tile(np.eye(4), (len(data.xpos), 1, 1))
    T[:, :3, :3] = data.xmat.reshape(-1, 3, 3)
    T[:, :3, 3] = data.xpos
    return T
