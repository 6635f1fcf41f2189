"""Crease-angle normals: split a mesh's vertices where its faces meet at a sharp edge.

Around each vertex, the faces that touch it fall into smooth fans: two faces
that share an edge through the vertex join the same fan when the angle
between their normals is at most the crease angle.  Each fan becomes one
vertex, whose normal is the normalised sum of its faces' unit normals (the
weights of clshade.normals.vertex_normals, and of VTK's vtkPolyDataNormals:
every face counts once, whatever its area or corner angle).  Flat faces stay
flat, curved surfaces stay smooth.  This is what VTK's
``compute_normals(feature_angle=..., split_vertices=True)``, three.js's
``toCreasedNormals`` and Blender's auto-smooth do.

Faces keep their order (G-buffer face ids keep their meaning).  Vertices at
exactly the same position are welded first, so a mesh whose faces were
already split (a cube with a vertex per face corner) is joined where its
faces meet smoothly; the weld is returned (``welded``) so that closedness
(clshade.topology) is still judged by shared edges after the split.
"""
from __future__ import annotations

import numpy as np

from . import normals as _normals
from . import topology as _topology
from . import validate as v


def check_angle(name: str, angle) -> float:
    """A crease angle in degrees, in [0, 180]; ValidationError names `name`."""
    return v.scalar(name, angle, minimum=0.0, maximum=180.0)


def weld(vertices: np.ndarray) -> np.ndarray:
    """(N,) int64: for each vertex, the lowest index of a vertex at exactly
    the same position (itself when it is unique).  vertices: (N, 3) float64."""
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    return first[inverse.reshape(-1)].astype(np.int64)


def split(vertices: np.ndarray, faces: np.ndarray, face_normals: np.ndarray, angle: float):
    """Split vertices along the edges whose faces meet at more than angle degrees.

    vertices: (N, 3) float64; faces: (M, 3) int vertex ids; face_normals:
    (M, 3) float64 unit normals (zero for degenerate faces: they join no fan
    and get vertices of their own with a zero normal).
    Returns (source (N2,) int64: the input vertex each new vertex copies;
    faces (M, 3) int32 in the new ids, in the same order; vertex_normals
    (N2, 3) float64 unit; welded (N2,) int64: for each new vertex, the new id
    that stands for its position, for topology).
    Vertices no face uses are kept, with a zero normal.  When nothing is
    split and no two vertices share a position, source is arange(N) and the
    faces are the input's.
    """
    f = np.asarray(faces, dtype=np.int64)
    m, n = f.shape[0], vertices.shape[0]
    rep = weld(vertices)                       # welded vertex of every input vertex
    wf = rep[f]                                # faces on welded vertices
    n_corners = 3 * m
    corner = np.arange(n_corners).reshape(m, 3)

    # Every edge of every face: welded ends a -> b, its face, the corners of a and b.
    a = wf.reshape(-1)
    b = np.roll(wf, -1, axis=1).reshape(-1)
    ca = corner.reshape(-1)
    cb = np.roll(corner, -1, axis=1).reshape(-1)
    face_of = np.repeat(np.arange(m), 3)
    ok = a != b                                # a face that repeats a vertex has no such edge
    a, b, ca, cb, face_of = a[ok], b[ok], ca[ok], cb[ok], face_of[ok]
    key = np.minimum(a, b) * n + np.maximum(a, b)
    order = np.argsort(key, kind="stable")
    key = key[order]
    # Manifold edges: an undirected edge of exactly two faces.  Edges of three
    # or more faces join nothing (feature edges, as in VTK's splitting).
    start = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    count = np.diff(np.r_[start, key.size])
    pair = start[count == 2]
    e1, e2 = order[pair], order[pair + 1]
    n1, n2 = face_normals[face_of[e1]], face_normals[face_of[e2]]
    usable = np.any(n1 != 0, axis=1) & np.any(n2 != 0, axis=1)
    # at 180 degrees every edge is smooth, whatever rounding does to the cosine
    smooth = usable & ((np.einsum("ij,ij->i", n1, n2) >= np.cos(np.radians(angle))) | (angle >= 180.0))
    e1, e2 = e1[smooth], e2[smooth]
    # join the corners at the same welded vertex on the two sides of each smooth edge
    same = a[e1] == a[e2]                      # both faces run the edge the same way (inconsistent)
    join_a = np.r_[ca[e1], cb[e1]]
    join_b = np.r_[np.where(same, ca[e2], cb[e2]), np.where(same, cb[e2], ca[e2])]
    label = _topology.components(n_corners, join_a, join_b)

    # One new vertex per (input vertex, fan).  Sorting by input vertex first
    # keeps an unsplit mesh's vertex order; unused vertices keep a slot.
    corner_vertex = f.reshape(-1)
    used = np.zeros(n, bool)
    used[corner_vertex] = True
    keys = np.r_[corner_vertex * n_corners + label, np.flatnonzero(~used) * n_corners]
    uniq, inverse = np.unique(keys, return_inverse=True)
    inverse = inverse.reshape(-1)
    source = uniq // n_corners
    new_faces = inverse[:n_corners].reshape(m, 3).astype(np.int32)
    # the fans' sums of face normals (bincount: several times faster than np.add.at)
    fan = inverse[:n_corners]
    acc = np.stack([np.bincount(fan, weights=np.repeat(face_normals[:, c], 3), minlength=uniq.size)
                    for c in range(3)], axis=1)
    vertex_normals = _normals.unit_rows(acc)
    # the new vertex standing for each position: the first new copy of its welded input vertex
    first_copy = np.empty(n, np.int64)
    first_copy[source[::-1]] = np.arange(uniq.size)[::-1]
    welded = first_copy[rep[source]]
    return source, new_faces, vertex_normals, welded
