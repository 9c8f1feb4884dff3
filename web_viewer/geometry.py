"""Triangle meshes of MuJoCo geoms in their own frame (numpy only, no server).

MuJoCo conventions (mjModel docs): ``geom_size`` holds half sizes; capsules and cylinders
run along the geom's z axis with radius ``size[0]`` and half length ``size[1]``; mesh
vertices are stored already re-centred in the geom frame that ``geom_pos``/``geom_quat``
place on the body.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from server.learning.validation import FloatArray

IntArray = NDArray[np.int32]
#: Geom groups MuJoCo's own viewer shows by default (3+ hold collision proxies).
VISIBLE_GROUPS = (0, 1, 2)
_SEGMENTS = 24


@dataclass(frozen=True)
class GeomMesh:
    """``vertices`` Shape (V, 3) [m], geom frame; ``faces`` Shape (F, 3); ``rgba`` in [0, 1]."""

    geom_id: int
    body_id: int
    vertices: FloatArray
    faces: IntArray
    rgba: FloatArray


def _box(half: FloatArray) -> tuple[FloatArray, IntArray]:
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = [tri for a, b, c, d in quads for tri in ((a, b, c), (a, c, d))]
    return corners * half, np.array(faces, np.int32)


def _lathe(profile_rz: FloatArray) -> tuple[FloatArray, IntArray]:
    """Surface of revolution about z of a (radius, z) profile whose ends have radius 0."""
    angles = np.linspace(0.0, 2.0 * np.pi, _SEGMENTS, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    vertices = np.concatenate(
        [np.column_stack([r * ring, np.full(_SEGMENTS, z)]) for r, z in profile_rz]
    )
    faces = []
    for i in range(len(profile_rz) - 1):
        for j in range(_SEGMENTS):
            a, b = i * _SEGMENTS + j, i * _SEGMENTS + (j + 1) % _SEGMENTS
            # counter-clockwise seen from outside, so three.js normals point outwards
            faces += [(a, b, b + _SEGMENTS), (a, b + _SEGMENTS, a + _SEGMENTS)]
    return vertices, np.array(faces, np.int32)


def _capsule(radius: float, half_length: float, hemisphere_rows: int = 6) -> FloatArray:
    """(radius, z) profile from the bottom pole to the top pole: two hemispheres."""
    lower = np.linspace(-np.pi / 2, 0.0, hemisphere_rows + 1)
    upper = np.linspace(0.0, np.pi / 2, hemisphere_rows + 1)
    return np.concatenate(
        [
            np.column_stack([radius * np.cos(lower), radius * np.sin(lower) - half_length]),
            np.column_stack([radius * np.cos(upper), radius * np.sin(upper) + half_length]),
        ]
    )


def primitive_mesh(geom_type: int, size: FloatArray) -> tuple[FloatArray, IntArray] | None:
    """Vertices and faces of a primitive geom, or None for types not drawn (planes, hfields)."""
    t = mujoco.mjtGeom
    if geom_type == t.mjGEOM_BOX:
        return _box(size)
    if geom_type in (t.mjGEOM_SPHERE, t.mjGEOM_ELLIPSOID):
        scale = size if geom_type == t.mjGEOM_ELLIPSOID else np.full(3, size[0])
        vertices, faces = _lathe(_capsule(1.0, 0.0, hemisphere_rows=8))
        return vertices * scale, faces
    if geom_type == t.mjGEOM_CAPSULE:
        return _lathe(_capsule(size[0], size[1]))
    if geom_type == t.mjGEOM_CYLINDER:
        r, h = size[0], size[1]
        return _lathe(np.array([[0.0, -h], [r, -h], [r, h], [0.0, h]]))
    return None


def geom_meshes(model: mujoco.MjModel) -> list[GeomMesh]:
    """Every visible geom of ``model`` as a mesh in its geom frame."""
    meshes = []
    for g in range(model.ngeom):
        if model.geom_group[g] not in VISIBLE_GROUPS or model.geom_rgba[g, 3] == 0.0:
            continue
        if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_MESH:
            m = model.geom_dataid[g]
            v0, nv = model.mesh_vertadr[m], model.mesh_vertnum[m]
            f0, nf = model.mesh_faceadr[m], model.mesh_facenum[m]
            shape: tuple[FloatArray, IntArray] | None = (
                np.array(model.mesh_vert[v0 : v0 + nv], np.float64),
                np.array(model.mesh_face[f0 : f0 + nf], np.int32),
            )
        else:
            shape = primitive_mesh(int(model.geom_type[g]), np.array(model.geom_size[g]))
        if shape is None:
            continue
        mat = model.geom_matid[g]
        rgba = model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]
        meshes.append(GeomMesh(g, int(model.geom_bodyid[g]), shape[0], shape[1], np.array(rgba)))
    return meshes
