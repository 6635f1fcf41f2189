"""Eye-space geometry of a whole scene: every object's mesh transformed by
model-view, concatenated into one vertex and one face list."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import normals, transforms
from . import validate as v


@dataclass(frozen=True)
class SceneGeometry:
    """All objects of a scene in eye space, float64.

    vertices: (V, 3) eye-space positions; vertex_normals: (V, 3) unit (zero
    where undefined); faces: (F, 3) int32 indices into vertices;
    face_material: (F,) int32 index into materials (one material per object);
    vertex_material: (V,) int32 the same per vertex (objects share no vertices);
    face_normals: (F, 3) unit Newell normals; face_centroids: (F, 3);
    materials: tuple of Material, one per object."""
    vertices: np.ndarray
    vertex_normals: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    vertex_material: np.ndarray
    face_normals: np.ndarray
    face_centroids: np.ndarray
    materials: tuple

    @property
    def n_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def n_faces(self) -> int:
        return self.faces.shape[0]


def eye_space_geometry(scene) -> SceneGeometry:
    """Transform every object of scene into eye space (positions by model-view,
    normals by its inverse-transpose) and concatenate them."""
    view = scene.camera.view
    parts = []
    offset = 0
    for index, obj in enumerate(scene.objects):
        mv = view @ obj.model
        nm = transforms.normal_matrix(mv)
        verts = transforms.transform_points(mv, obj.mesh.vertices)
        v.bounded_coordinates(f"objects[{index}] (eye-space vertices)", verts)
        parts.append((
            verts,
            normals.unit_rows(obj.mesh.vertex_normals @ nm.T),
            obj.mesh.faces + offset,
            np.full(obj.mesh.n_faces, index, dtype=np.int32),
            np.full(obj.mesh.n_vertices, index, dtype=np.int32),
            normals.unit_rows(obj.mesh.face_normals @ nm.T),
            verts[obj.mesh.faces].mean(axis=1),
        ))
        offset += obj.mesh.n_vertices
    cat = [np.concatenate(column) for column in zip(*parts)]
    return SceneGeometry(
        vertices=cat[0], vertex_normals=cat[1], faces=cat[2].astype(np.int32),
        face_material=cat[3], vertex_material=cat[4], face_normals=cat[5], face_centroids=cat[6],
        materials=tuple(o.material for o in scene.objects))
