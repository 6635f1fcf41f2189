"""Whether a triangle mesh bounds a solid, and which way its faces turn.

A mesh whose every directed edge (a -> b) occurs exactly once, together with
its reverse (b -> a) once, is a closed surface with consistently oriented
faces.  Seen from outside such a solid, a face turned away from the viewer
(a back face) always lies behind a front face of the same mesh, so the
rasterizer may skip it (see clshade.geometry.hidden_back_faces).
"""
from __future__ import annotations

import numpy as np


def components(n_vertices: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) label per vertex: vertices joined by the edges (a[k], b[k]) share
    a label (the smallest vertex id of their component).  Vectorised hooking
    and pointer jumping: a few passes over the edges for any mesh."""
    parent = np.arange(n_vertices, dtype=np.intp)
    a, b = a.astype(np.intp), b.astype(np.intp)
    while True:
        pa, pb = parent[a], parent[b]
        lo, hi = np.minimum(pa, pb), np.maximum(pa, pb)
        join = lo != hi
        if not join.any():
            return parent
        np.minimum.at(parent, hi[join], lo[join])     # hook the larger root under the smaller
        while True:                                   # then point every vertex at its root
            grand = parent[parent]
            if np.array_equal(grand, parent):
                break
            parent = grand


def outward_signs(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray | None:
    """(M,) int8 per face: +1 if its counter-clockwise normal points out of the
    solid its connected piece of surface bounds, -1 if it points in; None if
    the mesh is not a closed, consistently oriented surface (or has a face
    that repeats a vertex, or a piece that encloses no volume).

    vertices: (N, 3) float64; faces: (M, 3) integer vertex ids."""
    f = np.asarray(faces, dtype=np.int64)
    if f.shape[0] < 4 or np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return None
    n = int(f.max()) + 1
    a = f.reshape(-1)
    b = np.roll(f, -1, axis=1).reshape(-1)          # edges 0->1, 1->2, 2->0 of every face
    # One sort: the undirected edge, then its direction in the lowest bit.
    # Closed and consistent iff every undirected edge occurs exactly twice,
    # once each way: sorted keys then pair up as (2k, 2k + 1)
    # (an edge of four faces sorts as 2k, 2k, 2k + 1, 2k + 1 and fails too).
    keys = np.sort((np.minimum(a, b) * n + np.maximum(a, b)) * 2 + (a < b))
    if keys.size % 2 or np.any(keys[0::2] + 1 != keys[1::2]) or np.any(keys[0::2] & 1):
        return None
    # Each connected piece is its own closed surface; its enclosed volume
    # (divergence theorem, relative to the piece's first vertex for
    # accuracy) says which way its faces turn.  Pieces are oriented
    # separately: one modelled inside-out must not flip the others.
    v = np.asarray(vertices, dtype=np.float64)
    one_way = a < b                                  # each undirected edge once
    label = components(n, a[one_way], b[one_way])[f[:, 0]]
    origin = v[label]
    v0, v1, v2 = v[f[:, 0]] - origin, v[f[:, 1]] - origin, v[f[:, 2]] - origin
    volume6 = np.bincount(label, weights=np.einsum("ij,ij->i", v0, np.cross(v1, v2)), minlength=n)
    piece = volume6[label]
    if np.any(piece == 0):
        return None
    return np.where(piece > 0, 1, -1).astype(np.int8)


def outward_planes(vertices: np.ndarray, faces: np.ndarray, signs: np.ndarray):
    """The planes of the faces, with normals turned outwards (by signs, from
    outward_signs): (normal (M, 3), offset (M,), size (M,)) float64 such
    that a viewpoint e (model space) sees face k from outside iff
    normal[k] . e > offset[k], within size[k] * (1 + |e|) of rounding."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    v0 = v[f[:, 0]]
    normal = np.cross(v[f[:, 1]] - v0, v[f[:, 2]] - v0) * signs[:, None]
    length = np.linalg.norm(normal, axis=1)
    return normal, np.einsum("ij,ij->i", normal, v0), length * (1.0 + np.linalg.norm(v0, axis=1))
