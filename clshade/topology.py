"""Whether a triangle mesh bounds a solid, and which way its faces turn.

A mesh whose every directed edge (a -> b) occurs exactly once, together with
its reverse (b -> a) once, is a closed surface with consistently oriented
faces.  Seen from outside such a solid, a face turned away from the viewer
(a back face) always lies behind a front face of the same mesh, so the
rasterizer may skip it (see clshade.geometry.hidden_back_faces).
"""
from __future__ import annotations

import numpy as np


def closed_orientation(vertices: np.ndarray, faces: np.ndarray) -> int:
    """+1 if the mesh is a closed, consistently oriented surface whose faces
    wind counter-clockwise seen from outside (positive enclosed volume), -1
    if they wind the other way, 0 if it is not closed, not consistently
    oriented, or has a face that repeats a vertex.

    vertices: (N, 3) float64; faces: (M, 3) integer vertex ids."""
    f = np.asarray(faces, dtype=np.int64)
    if f.shape[0] < 4 or np.any((f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 2] == f[:, 0])):
        return 0
    n = int(f.max()) + 1
    a = f.reshape(-1)
    b = np.roll(f, -1, axis=1).reshape(-1)          # edges 0->1, 1->2, 2->0 of every face
    # One sort: the undirected edge, then its direction in the lowest bit.
    # Closed and consistent iff every undirected edge occurs exactly twice,
    # once each way: sorted keys then pair up as (2k, 2k + 1).
    keys = np.sort((np.minimum(a, b) * n + np.maximum(a, b)) * 2 + (a < b))
    # (an edge of four faces sorts as 2k, 2k, 2k + 1, 2k + 1 and fails too)
    if keys.size % 2 or np.any(keys[0::2] + 1 != keys[1::2]) or np.any(keys[0::2] & 1):
        return 0
    v = np.asarray(vertices, dtype=np.float64)
    v0, v1, v2 = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    # six times the enclosed volume (divergence theorem), relative to the centroid for accuracy
    c = v.mean(axis=0)
    volume6 = np.einsum("ij,ij->", v0 - c, np.cross(v1 - c, v2 - c))
    if volume6 == 0:
        return 0
    return 1 if volume6 > 0 else -1
