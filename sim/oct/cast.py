"""Ray casting in a MuJoCo scene for the OCT, by two interchangeable engines.

``MujocoCaster`` uses MuJoCo's own ray functions, the source of truth: ``mj_multiRay`` when all
rays share an origin, otherwise ``mj_ray`` / ``mj_rayMesh`` one ray at a time (slow for whole
volumes: docs/notes.md#oct-ray-casting-throughput). Its normals are the flat facet normals
MuJoCo returns.

``EmbreeCaster`` does bulk volumes: the posed meshes (``model.mesh_vert``/``mesh_face`` placed
by ``data.geom_xpos``/``geom_xmat``) go to open3d's ``RaycastingScene`` (Embree, float32),
which only picks the triangle; the hit distance is recomputed on that triangle in float64
(Moeller-Trumbore), so both engines agree to ~1e-12 m. Capsules, spheres, cylinders (the
needle of seed 001) and boxes are intersected analytically. Normals: ``"facet"`` (as MuJoCo)
or ``"smooth"``: area-weighted vertex normals of the posed MuJoCo mesh interpolated with the
barycentric coordinates (Phong), which removes the faceting of a tessellated lens (facets of
the cornea cap tilt its normal by up to 1.4 deg; MuJoCo's own ``mesh_normal`` of these STL
caps are not smooth normals and are not used).

Both cast (N, 3) origins and unit directions in the world frame [m] and return distances (N,)
with NaN for a miss; ``cast_group`` takes one geom group or several (a calibration scene sees
retina, instruments and fixtures). Geoms with alpha 0 are never hit (as in MuJoCo); the eye
is static, so rays are cast with flg_static = 1.
"""

from __future__ import annotations

from collections import OrderedDict

import mujoco
import numpy as np
import open3d as o3d

from ..errors import OctError

_NO_HIT = -1.0
_CUTOFF = 10.0                        # [m] mj_multiRay ignores geoms further than this
_G = mujoco.mjtGeom
NORMALS = ("facet", "smooth")
_PRIMITIVES = {_G.mjGEOM_CAPSULE: "capsule", _G.mjGEOM_SPHERE: "sphere",
               _G.mjGEOM_CYLINDER: "cylinder", _G.mjGEOM_BOX: "box"}


def find_geom(model: mujoco.MjModel, name: str) -> int:
    """Id of the geom called ``name`` or ``<prefix>/name`` (attached models); exactly one."""
    names = [model.geom(i).name for i in range(model.ngeom)]
    ids = [i for i, n in enumerate(names) if n == name or n.endswith("/" + name)]
    if len(ids) != 1:
        raise OctError(f"expected one geom named {name!r}, got {len(ids)} among {names[:12]}...")
    return ids[0]


def group_mask(group) -> np.ndarray:
    """mjvOption-style geomgroup mask (6,) uint8 selecting one group (int) or several."""
    mask = np.zeros(6, dtype=np.uint8)
    mask[np.atleast_1d(np.asarray(group, dtype=int))] = 1
    return mask


class MujocoCaster:
    """MuJoCo's ray functions over (model, data); facet normals only."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data

    def cast_surface(self, geom: int, origins, dirs, normals: str = "facet"):
        """Hits of one mesh geom: distances (N,), normals (N, 3) (mj_rayMesh per ray)."""
        if normals != "facet":
            raise OctError(f"MujocoCaster: expected normals='facet', got {normals!r}")
        dist, nrm, buf = np.full(len(origins), np.nan), np.zeros((len(origins), 3)), np.zeros(3)
        for i in range(len(origins)):
            t = mujoco.mj_rayMesh(self.model, self.data, geom, origins[i], dirs[i], buf)
            if t != _NO_HIT:
                dist[i], nrm[i] = t, buf
        return dist, nrm

    def cast_group(self, group, origins, dirs):
        """Nearest hit in a geom group (int) or groups: distances (N,), geom ids (N,) (-1:
        none)."""
        n = len(origins)
        dist, geom = np.empty(n), np.empty(n, dtype=np.int32)
        mask = group_mask(group)
        if np.all(origins == origins[0]):
            flat = np.ascontiguousarray(dirs).ravel()
            mujoco.mj_multiRay(self.model, self.data, origins[0], flat, mask, 1, -1, geom, dist,
                               None, n, _CUTOFF)
        else:
            gid = np.zeros(1, dtype=np.int32)
            for i in range(n):
                dist[i] = mujoco.mj_ray(self.model, self.data, origins[i], dirs[i], mask, 1, -1,
                                        gid, None)
                geom[i] = gid[0]
        miss = (dist == _NO_HIT) | (geom < 0)
        dist[miss], geom[miss] = np.nan, -1
        return dist, geom


class _MeshSet:
    """Posed triangles of some mesh geoms in one Embree scene, shifted by ``shift`` [m]."""

    def __init__(self, model, data, geoms, shift):
        self.scene = o3d.t.geometry.RaycastingScene()
        verts, faces, owner, first = [], [], [], []
        nv = nf = 0
        for g in geoms:
            mid = model.geom_dataid[g]
            R, t = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g] - shift
            va, vn = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
            fa, fn = model.mesh_faceadr[mid], model.mesh_facenum[mid]
            v = model.mesh_vert[va:va + vn].astype(np.float64) @ R.T + t
            f = model.mesh_face[fa:fa + fn]
            self.scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)),
                                     o3d.core.Tensor(f.astype(np.uint32)))
            verts.append(v)
            faces.append(f + nv)
            owner.append(np.full(fn, g, dtype=np.int32))
            first.append(nf)
            nv, nf = nv + vn, nf + fn
        self.verts, self.faces = np.vstack(verts), np.vstack(faces)
        self.owner, self.first = np.concatenate(owner), np.asarray(first)
        self._vertex_normals = None

    @property
    def vertex_normals(self) -> np.ndarray:
        """(V, 3) unit area-weighted vertex normals, computed on first use."""
        if self._vertex_normals is None:
            tri = self.verts[self.faces]
            fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            acc = np.zeros_like(self.verts)
            for k in range(3):
                np.add.at(acc, self.faces[:, k], fn)
            self._vertex_normals = acc / np.linalg.norm(acc, axis=1, keepdims=True)
        return self._vertex_normals

    def cast(self, origins, dirs, normals: str):
        """Distances (N,) (NaN miss), normals (N, 3), geom ids (N,) (-1 miss)."""
        rays = np.hstack([origins, dirs]).astype(np.float32)
        ans = self.scene.cast_rays(o3d.core.Tensor(rays))
        hit = np.isfinite(ans["t_hit"].numpy())
        tri = self.first[ans["geometry_ids"].numpy()[hit]] + ans["primitive_ids"].numpy()[hit]
        dist, nrm = np.full(len(origins), np.nan), np.zeros((len(origins), 3))
        geom = np.full(len(origins), -1, dtype=np.int32)
        t, b1, b2, facet = _triangle_hit(self.verts[self.faces[tri]], origins[hit], dirs[hit])
        dist[hit], geom[hit] = t, self.owner[tri]
        if normals == "smooth":
            n3 = self.vertex_normals[self.faces[tri]]                   # (K, 3 corners, 3)
            facet = ((1 - b1 - b2)[:, None] * n3[:, 0] + b1[:, None] * n3[:, 1]
                     + b2[:, None] * n3[:, 2])
        nrm[hit] = facet / np.linalg.norm(facet, axis=1, keepdims=True)
        return dist, nrm, geom


class EmbreeCaster:
    """Embree (open3d) for meshes with float64 refinement, analytic capsules, spheres,
    cylinders and boxes.
    Scenes are kept between casts and rebuilt when their geoms move; ``embree_caster`` keeps
    casters between calls."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData):
        self.model, self.data = model, data
        self._mesh = model.geom_type == mujoco.mjtGeom.mjGEOM_MESH
        self.shift = data.geom_xpos[self._mesh].mean(axis=0) if self._mesh.any() else np.zeros(3)
        self._sets = {}

    def cast_surface(self, geom: int, origins, dirs, normals: str = "smooth"):
        """Hits of one mesh geom: distances (N,), unit normals (N, 3)."""
        if normals not in NORMALS:
            raise OctError(f"normals: expected one of {NORMALS}, got {normals!r}")
        dist, nrm, _ = self._set(("geom", geom), [geom]).cast(origins - self.shift, dirs, normals)
        return dist, nrm

    def cast_group(self, group, origins, dirs):
        """Nearest hit in a geom group (int) or groups: distances (N,), geom ids (N,) (-1:
        none)."""
        groups = tuple(sorted(set(np.atleast_1d(np.asarray(group, dtype=int)).tolist())))
        in_group = np.isin(self.model.geom_group, groups) & (self.model.geom_rgba[:, 3] > 0)
        meshes = np.flatnonzero(in_group & self._mesh)
        dist, geom = np.full(len(origins), np.nan), np.full(len(origins), -1, dtype=np.int32)
        if len(meshes):
            key = ("group", groups[0] if len(groups) == 1 else groups)
            dist, _, geom = self._set(key, meshes).cast(
                origins - self.shift, dirs, "facet")
        prims = np.flatnonzero(in_group & ~self._mesh)
        if len(prims):
            t, g = self._primitives(prims, origins - self.shift, dirs)
            closer = t < np.where(np.isnan(dist), np.inf, dist)
            dist[closer], geom[closer] = t[closer], g[closer]
        return dist, geom

    def _set(self, key, geoms) -> _MeshSet:
        """The Embree scene of ``geoms``, rebuilt only when one of them has moved."""
        pose = (self.data.geom_xpos[geoms].tobytes(), self.data.geom_xmat[geoms].tobytes())
        if key not in self._sets or self._sets[key][0] != pose:
            self._sets[key] = (pose, _MeshSet(self.model, self.data, geoms, self.shift))
        return self._sets[key][1]

    def _primitives(self, geoms, o, d):
        """Nearest analytic hit among capsule/sphere/cylinder/box geoms: distances (N,) (inf:
        none), geom ids (N,). Only ray-geom pairs that may meet (``_candidates``) are solved."""
        for g in geoms:
            if int(self.model.geom_type[g]) not in _PRIMITIVES:
                raise OctError(f"EmbreeCaster: expected mesh, capsule, sphere, cylinder or box "
                               f"geoms, got type {mujoco.mjtGeom(self.model.geom_type[g]).name} "
                               f"for geom {self.model.geom(g).name!r}; use engine='mujoco'")
        types, size = self.model.geom_type[geoms], self.model.geom_size[geoms]
        c = self.data.geom_xpos[geoms] - self.shift
        R = self.data.geom_xmat[geoms].reshape(-1, 3, 3)
        i, k = _candidates(types, size, c, R, o, d)
        t = np.full(len(i), np.nan)
        for kind in np.unique(types[k]):
            sel = types[k] == kind
            t[sel] = _primitive_hit(int(kind), o[i[sel]], d[i[sel]], c[k[sel]], R[k[sel]],
                                    size[k[sel]])
        t = np.nan_to_num(t, nan=np.inf)
        best = np.full(len(o), np.inf)
        np.minimum.at(best, i, t)
        geom = np.full(len(o), -1, dtype=np.int32)
        win = np.isfinite(t) & (t == best[i])
        geom[i[win]] = geoms[k[win]]
        return best, geom


_CASTERS: OrderedDict = OrderedDict()        # (id(model), id(data)) -> EmbreeCaster
_KEEP = 2


def embree_caster(model: mujoco.MjModel, data: mujoco.MjData) -> EmbreeCaster:
    """The EmbreeCaster of (model, data), reused across C-scans (the last two scenes kept)."""
    key = (id(model), id(data))
    caster = _CASTERS.pop(key, None)
    if caster is None or caster.model is not model or caster.data is not data:
        caster = EmbreeCaster(model, data)
    _CASTERS[key] = caster
    while len(_CASTERS) > _KEEP:
        _CASTERS.popitem(last=False)
    return caster


def _candidates(types, size, c, R, o, d) -> tuple[np.ndarray, np.ndarray]:
    """Ray-geom pairs (i, k) (M,) each that may meet: the ray passes within the bounding
    sphere of geom k and, for capsules and cylinders (a long thin needle shaft), within the
    radius of its axis line. Rays (N, 3); geoms: types, sizes (C, 3), centres (C, 3), R."""
    along = d @ c.T - np.einsum("ij,ij->i", o, d)[:, None]                 # (N, C)
    off2 = (c * c).sum(1) - 2 * o @ c.T + (o * o).sum(1)[:, None] - along ** 2
    reach = np.where(types == _G.mjGEOM_BOX, np.linalg.norm(size, axis=1),
                     size[:, 0] + np.where(types == _G.mjGEOM_SPHERE, 0.0, size[:, 1]))
    i, k = np.nonzero(off2 <= reach ** 2 + 1e-12)
    axial_geom = (types == _G.mjGEOM_CAPSULE) | (types == _G.mjGEOM_CYLINDER)    # (C,)
    axial = np.flatnonzero(axial_geom[k])
    n = _cross(d[i[axial]], R[k[axial], :, 2])                  # normal of ray and axis
    norm = np.linalg.norm(n, axis=1)
    gap = np.abs(_dot(c[k[axial]] - o[i[axial]], n))             # line distance * norm
    far = (norm > 1e-9) & (gap > (size[k[axial], 0] * (1 + 1e-9) + 1e-12) * norm)
    keep = np.ones(len(i), dtype=bool)
    keep[axial[far]] = False
    return i[keep], k[keep]


def _primitive_hit(kind: int, o, d, c, R, size) -> np.ndarray:
    """Entry distances (K,) (NaN: miss) of rays (K, 3) into K geoms of one type, centred at c
    (K, 3) with orientations R (K, 3, 3) and MuJoCo sizes (K, 3) [m]."""
    if kind == _G.mjGEOM_BOX:
        return ray_box(o, d, c, R, size)
    half = (0.0 if kind == _G.mjGEOM_SPHERE else size[:, 1:2]) * R[:, :, 2]
    hit = ray_cylinder if kind == _G.mjGEOM_CYLINDER else ray_capsule
    return hit(o, d, c - half, c + half, size[:, 0])


def _side_hit(oa: np.ndarray, d: np.ndarray, ba, r):
    """Entry into the side of the infinite cylinder of axis a -> b and radius r, shared by
    ``ray_cylinder`` and ``ray_capsule``, from oa = o - a (N, 3) and ba = b - a ((3,) or
    (N, 3)) [m]: t (N,) along the ray, y (N,) its axial coordinate times |b - a|, side (N,)
    bool (entered between a and b), the discriminant h (N,) and |b - a|^2, d . (b - a),
    (o - a) . (b - a)."""
    baba, bard, baoa = _dot(ba, ba), _dot(d, ba), _dot(oa, ba)
    A = baba - bard ** 2
    B = baba * _dot(d, oa) - baoa * bard
    C = baba * _dot(oa, oa) - baoa ** 2 - r * r * baba
    h = B * B - A * C
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-B - np.sqrt(h)) / A
        y = baoa + t * bard
        side = (h >= 0) & (A > 1e-30 * baba) & (y > 0) & (y < baba)
    return t, y, side, h, baba, bard, baoa


def ray_cylinder(o: np.ndarray, d: np.ndarray, a, b, r) -> np.ndarray:
    """Entry distance (N,) of rays o + t d (N, 3) (unit d, origins outside) into capped
    cylinders of axis a -> b ((3,) or (N, 3)) and radius r (scalar or (N,)) [m]; NaN for a
    miss. The side of the infinite cylinder if it is entered between the caps, else the cap on
    the near side (the one at a when the ray runs along a -> b) if hit inside its disc."""
    ba, oa = b - a, o - a
    ts, y, side, h, baba, bard, baoa = _side_hit(oa, d, ba, r)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap_b = bard < 0
        tc = (np.where(cap_b, baba, 0.0) - baoa) / bard
        rim = oa + tc[:, None] * d - np.where(cap_b[:, None], ba, 0.0)
        in_disc = (_dot(rim, rim) <= r * r) & (h >= 0)
        t = np.where(side, ts, np.where(in_disc, tc, np.nan))
    t[~(t >= 0)] = np.nan
    return t


def ray_box(o: np.ndarray, d: np.ndarray, c, R, half) -> np.ndarray:
    """Entry distance (N,) of rays o + t d (N, 3) (unit d, origins outside) into boxes centred
    at c ((3,) or (N, 3)), axes the columns of R ((3, 3) or (N, 3, 3)), half sizes half ((3,)
    or (N, 3)) [m]; NaN for a miss (slab method in the box frame)."""
    R = np.broadcast_to(R, (len(o), 3, 3))
    lo = np.einsum("nji,nj->ni", R, o - c)                      # R^T (o - c)
    ld = np.einsum("nji,nj->ni", R, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - lo) / ld, (half - lo) / ld
        near = np.nanmax(np.minimum(t1, t2), axis=1)
        far = np.nanmin(np.maximum(t1, t2), axis=1)
    return np.where((near <= far) & (near >= 0), near, np.nan)


def ray_capsule(o: np.ndarray, d: np.ndarray, a, b, r) -> np.ndarray:
    """Entry distance (N,) of rays o + t d (N, 3) (unit d, origins outside) into capsules of
    axis a -> b ((3,) or (N, 3)) and radius r (scalar or (N,)) [m]; NaN for a miss; a == b is
    a sphere. Cylinder, then the cap on the near side (I. Quilez's capsule intersection)."""
    oa, ob = o - a, o - b
    tc, y, side, _, _, bard, _ = _side_hit(oa, d, b - a, r)
    with np.errstate(divide="ignore", invalid="ignore"):
        near_a = np.where(np.isfinite(y), y <= 0, bard > 0)
        oc = np.where(near_a[:, None], oa, ob)
        bc = _dot(d, oc)
        hc = bc * bc - (_dot(oc, oc) - r * r)
        t = np.where(side, tc, np.where(hc >= 0, -bc - np.sqrt(hc), np.nan))
    t[~(t >= 0)] = np.nan
    return t


def _dot(x, y):
    return np.einsum("...j,...j->...", x, y)


def _cross(a, b):
    """Row-wise cross product of (N, 3) arrays (faster than np.cross for this shape)."""
    a0, a1, a2, b0, b1, b2 = a[:, 0], a[:, 1], a[:, 2], b[:, 0], b[:, 1], b[:, 2]
    return np.column_stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def _triangle_hit(tri: np.ndarray, o: np.ndarray, d: np.ndarray):
    """Moeller-Trumbore in float64 on (K, 3, 3) triangles: distance, barycentric (b1, b2) and
    the (unnormalised) facet normal."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    p = _cross(d, e2)
    inv = 1.0 / _dot(e1, p)
    s = o - tri[:, 0]
    q = _cross(s, e1)
    return _dot(e2, q) * inv, _dot(s, p) * inv, _dot(d, q) * inv, _cross(e1, e2)
