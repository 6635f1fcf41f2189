"""Clipping of triangles against one clip-space plane, vectorised.

A triangle is carried as its clip-space corners (T, 3, 4) and, per corner,
that corner's barycentric coordinates in the original mesh face (T, 3, 3), so
that a pixel of a clipped piece still knows where it lies on the original face.
"""
from __future__ import annotations

import numpy as np


def _lerp_inside_out(c_in, c_out, b_in, b_out, d_in, d_out):
    """Point where the edge from an inside to an outside corner meets the plane.

    Always interpolated from the inside corner, so the two triangles sharing an
    edge compute bit-identical points (no cracks along the clip line)."""
    t = (d_in / (d_in - d_out))[:, None]
    return c_in + t * (c_out - c_in), b_in + t * (b_out - b_in)


def clip_triangles(clip: np.ndarray, bary: np.ndarray, face: np.ndarray, plane: np.ndarray):
    """Keep the part of each triangle where dot(plane, corner) >= 0.

    clip: (T, 3, 4) float64 clip-space corners; bary: (T, 3, 3) float64;
    face: (T,) int32 original face ids; plane: (4,) float64.
    Returns the same three arrays for the clipped set: triangles fully inside
    are kept as they are, fully outside dropped, and crossing ones replaced by
    one or two triangles with the original winding.
    """
    d = clip @ plane                                   # (T, 3) signed distances
    inside = d >= 0
    n_in = inside.sum(axis=1)
    keep = n_in == 3
    out_clip, out_bary, out_face = [clip[keep]], [bary[keep]], [face[keep]]

    for count in (1, 2):
        sel = np.flatnonzero(n_in == count)
        if sel.size == 0:
            continue
        # Rotate each triangle so that the corner that is alone on its side
        # (the inside one for count 1, the outside one for count 2) comes first;
        # a cyclic rotation keeps the winding.
        lone = np.argmax(inside[sel] if count == 1 else ~inside[sel], axis=1)
        order = (lone[:, None] + np.arange(3)[None, :]) % 3
        c = np.take_along_axis(clip[sel], order[:, :, None], axis=1)
        b = np.take_along_axis(bary[sel], order[:, :, None], axis=1)
        dd = np.take_along_axis(d[sel], order, axis=1)
        f = face[sel]
        if count == 1:
            # corner 0 inside: polygon 0, e01, e02
            c01, b01 = _lerp_inside_out(c[:, 0], c[:, 1], b[:, 0], b[:, 1], dd[:, 0], dd[:, 1])
            c02, b02 = _lerp_inside_out(c[:, 0], c[:, 2], b[:, 0], b[:, 2], dd[:, 0], dd[:, 2])
            out_clip.append(np.stack([c[:, 0], c01, c02], axis=1))
            out_bary.append(np.stack([b[:, 0], b01, b02], axis=1))
            out_face.append(f)
        else:
            # corner 0 outside: polygon 1, 2, e20, e10 -> triangles (1, 2, e20), (1, e20, e10)
            c20, b20 = _lerp_inside_out(c[:, 2], c[:, 0], b[:, 2], b[:, 0], dd[:, 2], dd[:, 0])
            c10, b10 = _lerp_inside_out(c[:, 1], c[:, 0], b[:, 1], b[:, 0], dd[:, 1], dd[:, 0])
            out_clip += [np.stack([c[:, 1], c[:, 2], c20], axis=1), np.stack([c[:, 1], c20, c10], axis=1)]
            out_bary += [np.stack([b[:, 1], b[:, 2], b20], axis=1), np.stack([b[:, 1], b20, b10], axis=1)]
            out_face += [f, f]
    return np.concatenate(out_clip), np.concatenate(out_bary), np.concatenate(out_face)
