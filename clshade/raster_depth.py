"""Depth-only rasterization (shadow maps): clshade.raster_compiled's
projection, clipping, triangle setup and binning, then a scan that keeps
only each pixel's nearest depth.

A shadow map needs the depth of the nearest surface per texel and nothing
else: no face id, material id or barycentrics.  depth_map runs the same
steps 1-3 as raster_compiled.scan (project_vertices, classify_faces,
setup_triangles, fill_bins: the same fixed-point corners, top-left rule,
near-plane and guard-band clipping through clshade.raster's numpy clipping,
the same depth plane per triangle) and then scan_depth_bands, which covers
the same pixels as raster_compiled.scan_bands and computes the same float32
window depth at each, in the same order of operations.  The full
rasterizer keeps the smallest (depth, face id) per pixel, whose depth is
the smallest depth: so a pixel's depth here is bit for bit the G-buffer's
(tests/test_raster_depth.py), and a pixel is covered here exactly where
the G-buffer's face id is not -1.

The scan writes the map itself (no G-buffer-sized intermediate): window
depth as it is, or converted to depth along the map's axis in world units
(float64, then float32) in clshade.shadows.linear_depth's order of
operations, with a fixed value where nothing is covered.
"""
from __future__ import annotations

import numba
import numpy as np

from . import raster_compiled as rc

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")

#: scan_depth_bands' output modes
WINDOW, PERSPECTIVE, ORTHOGRAPHIC = 0, 1, 2


@_jit
def scan_depth_bands(start, stride, band_shift, small_box, offsets, items, real, ints, width, height,
                     mode, near, far, empty_value, out, best, row_lo, row_hi):
    """Rasterize bands start, start + stride, ... of the triangles set up by
    raster_compiled.setup_triangles (real, ints; band b's triangles are
    items[offsets[b]:offsets[b + 1]]) into out (H, W) float32, every pixel
    of the bands written:

    - mode WINDOW: the smallest float32 window depth (z_ndc + 1) / 2 of the
      fragments (raster_compiled.scan_bands' depth), +inf where none;
    - mode PERSPECTIVE / ORTHOGRAPHIC: that depth d as distance along the
      axis of a perspective / orthographic map with planes near, far
      (float64: far n / (far - d (far - n)), or n + d (far - n)), rounded to
      float32; empty_value where no fragment.

    Scratch: best (float32, 2**band_shift * W entries), row_lo, row_hi
    (int64, 2**band_shift entries).  best holds +inf between bands: only
    the columns triangles reached in a row (row_lo..row_hi, their boxes) are
    read out and reset, and the rest of the row is written empty at once
    (a shadow map is mostly empty)."""
    n_bands = offsets.shape[0] - 1
    band_rows = 1 << band_shift
    span = far - near
    fn = far * near
    empty_window = np.float32(np.inf)
    best[:] = np.inf
    for band in range(start, n_bands, stride):
        gy0 = band << band_shift
        gy1 = min(gy0 + band_rows, height) - 1
        row_lo[:] = width
        row_hi[:] = -1
        for j in range(offsets[band], offsets[band + 1]):
            t = items[j]
            x0 = ints[t, rc._X0]
            y0 = ints[t, rc._Y0]
            row_a = max(ints[t, rc._R0], gy0 - y0)
            row_b = min(ints[t, rc._R0] + ints[t, rc._NR] - 1, gy1 - y0)
            z0 = real[t, rc._Z0]
            zx = real[t, rc._ZX]
            zy = real[t, rc._ZY]
            bw = ints[t, rc._BW]
            for row in range(row_a, row_b + 1):         # the box's columns, as far as the rows go
                r = y0 + row - gy0
                row_lo[r] = min(row_lo[r], x0)
                row_hi[r] = max(row_hi[r], x0 + bw - 1)
            if bw <= small_box:
                # raster_compiled.scan_bands' narrow boxes: each pixel's edge functions
                e0 = real[t, rc._E0]
                e1 = real[t, rc._E0 + 1]
                e2 = real[t, rc._E0 + 2]
                sx0 = real[t, rc._SX]
                sx1 = real[t, rc._SX + 1]
                sx2 = real[t, rc._SX + 2]
                sy0 = real[t, rc._SY]
                sy1 = real[t, rc._SY + 1]
                sy2 = real[t, rc._SY + 2]
                for row in range(row_a, row_b + 1):
                    row_f = float(row)
                    n0 = e0 + sy0 * row_f
                    n1 = e1 + sy1 * row_f
                    n2 = e2 + sy2 * row_f
                    base = (y0 + row - gy0) * width + x0
                    first = -1
                    z_first = 0.0
                    for c in range(bw):
                        c_f = float(c)
                        if min(min(n0 + sx0 * c_f, n1 + sx1 * c_f), n2 + sx2 * c_f) < 0:
                            continue
                        if first < 0:
                            first = c
                            z_first = (z0 + zy * row_f) + zx * c_f
                        zc = z_first + zx * float(c - first)
                        if zc >= -1.0 and zc <= 1.0:
                            dz = np.float32((zc + 1.0) * 0.5)
                            if dz < best[base + c]:
                                best[base + c] = dz
                continue
            last_col = bw - 1.0
            for row in range(row_a, row_b + 1):
                # raster._spans: the covered local columns of this row, exactly
                row_f = float(row)
                lo = 0.0
                hi = last_col
                for i in range(3):
                    sx = real[t, rc._SX + i]
                    if sx != 0:
                        f = rc._floor((real[t, rc._E0 + i] + real[t, rc._SY + i] * row_f) / abs(sx))
                        if sx > 0:
                            lo = max(lo, -f)
                        else:
                            hi = min(hi, f)
                if lo > hi:
                    continue
                z_first = (z0 + zy * row_f) + zx * lo
                first = int(lo)
                base = (y0 + row - gy0) * width + x0
                for c in range(first, int(hi) + 1):
                    zc = z_first + zx * float(c - first)
                    if zc >= -1.0 and zc <= 1.0:
                        dz = np.float32((zc + 1.0) * 0.5)
                        if dz < best[base + c]:
                            best[base + c] = dz
        blank = empty_window if mode == WINDOW else empty_value
        for y in range(gy0, gy1 + 1):
            r = y - gy0
            k0 = r * width
            lo = max(row_lo[r], 0)
            hi = min(row_hi[r], width - 1)
            if hi < lo:
                out[y, :] = blank
                continue
            out[y, :lo] = blank
            out[y, hi + 1:] = blank
            for x in range(lo, hi + 1):
                b = best[k0 + x]
                best[k0 + x] = np.inf
                if mode == WINDOW:
                    out[y, x] = b
                elif b == np.inf:
                    out[y, x] = empty_value
                else:
                    d = float(b) * span
                    if mode == PERSPECTIVE:
                        d = fn / (far - d)
                    else:
                        d = d + near
                    out[y, x] = np.float32(d)


@_jit
def turned_away(normal, offset, size, viewpoint, scale, directional, out):
    """out (M,) bool: for each face plane (normal (M, 3), offset, size (M,)
    float64, clshade.topology.outward_planes), whether it turns away from a
    viewpoint (3,) by more than 1e-9 size scale: offset - normal . viewpoint
    for a point, normal . viewpoint for a direction of travel (directional).
    The dot product in clshade.transforms.apply_rows' order, so the answer is
    numpy's (clshade.shadows._turned_away) bit for bit."""
    e0 = viewpoint[0]
    e1 = viewpoint[1]
    e2 = viewpoint[2]
    for k in range(normal.shape[0]):
        dot = (normal[k, 0] * e0 + normal[k, 1] * e1) + normal[k, 2] * e2
        value = dot if directional else offset[k] - dot
        out[k] = value > (1e-9 * size[k]) * scale


def depth_map(vertices, projection, faces, hidden, width, height, out, mode=WINDOW, near=0.0, far=1.0,
              empty_value=np.inf, threads=None) -> np.ndarray:
    """Rasterize depth only into out (H, W) float32 (scan_depth_bands'
    modes), and return it.

    vertices: (V, 3) float64 (the space projection starts from); projection:
    (4, 4) float64 to clip space; faces: (F, 3) int32; hidden: (F,) bool
    faces not to scan, or None; threads: as clshade.raster.rasterize's.
    Coverage, clipping and depth are clshade.raster.rasterize's."""
    from .raster import _clip_pieces, _map, _pool, _project, _thread_count
    if out.shape != (height, width) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"depth_map: out must be a C-contiguous ({height}, {width}) float32 array")
    threads = _thread_count(threads)
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    projection = np.ascontiguousarray(projection, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int32)

    def contiguous(a, t=np.float64):
        return np.ascontiguousarray(a, dtype=t)

    def clip_faces(clip, clipped):
        # as clshade.raster._rasterize_compiled's: the numpy back end's own clipping
        pieces_clip, _, pieces_face = _clip_pieces(clip[faces[clipped]], clipped)
        return tuple(contiguous(a) for a in _project(pieces_clip, width, height)), contiguous(pieces_face, np.int32)

    buffers: list = []
    try:
        with _pool(threads) as pool:
            n_tasks = 1 if pool is None else 4 * threads
            _scan_depth(vertices, projection, faces, hidden, width, height, clip_faces, out, mode, near, far,
                        empty_value, lambda fn, items: _map(pool, fn, items), n_tasks, buffers)
    finally:
        for buf in buffers:
            rc._SCRATCH.give(buf)
    return out


def _scan_depth(vertices, projection, faces, hidden, width, height, clip_faces, out, mode, near, far, empty_value,
                map_tasks, n_tasks, buffers):
    # raster_compiled._scan's steps 1-3, then the depth-only scan
    scratch = lambda specs: rc._scratch(buffers, specs)      # noqa: E731
    n_vertices = vertices.shape[0]
    clip, codes, *window = scratch([((n_vertices, 4), np.float64), ((n_vertices,), np.uint8)]
                                   + [((n_vertices,), np.float64)] * 4)
    window = tuple(window)
    map_tasks(lambda r: rc.project_vertices(*r, vertices, projection, clip, width, height, codes, *window),
              rc._ranges(n_vertices, n_tasks))
    simple, clipped = scratch([((faces.shape[0],), np.int32)] * 2)
    skip = hidden is not None
    n_simple, n_clipped = rc.classify_faces(faces, codes, np.ascontiguousarray(hidden, np.bool_) if skip
                                            else np.zeros(1, np.bool_), skip, simple, clipped)
    simple, clipped = simple[:n_simple], clipped[:n_clipped]
    (piece_x, piece_y, piece_inv_w, piece_z), piece_face = clip_faces(clip, clipped)

    n_tri = n_simple + piece_face.shape[0]
    real, ints, tri_face = scratch([((n_tri, rc.N_REAL), np.float64), ((n_tri, rc.N_INT), np.int64),
                                    ((n_tri,), np.int32)])
    shift = rc.BAND_SHIFT
    n_bands = (height + (1 << shift) - 1) >> shift
    ranges = rc._ranges(n_tri, n_tasks)
    counts = np.zeros((len(ranges), n_bands), np.int64)
    args = (*window, faces, simple, piece_x, piece_y, piece_inv_w, piece_z, piece_face, width, height, shift,
            real, ints, tri_face)
    map_tasks(lambda k: rc.setup_triangles(*ranges[k], *args, counts[k], np.empty((5, 3))), range(len(ranges)))
    offsets = np.zeros(n_bands + 1, np.int64)
    np.cumsum(counts.sum(axis=0), out=offsets[1:])
    starts = offsets[None, :-1] + np.cumsum(counts, axis=0) - counts
    items, = scratch([((int(offsets[-1]),), np.int32)])
    map_tasks(lambda k: rc.fill_bins(*ranges[k], ints, starts[k], items), range(len(ranges)))

    stride = max(1, min(n_tasks, n_bands))
    map_tasks(lambda s: scan_depth_bands(s, stride, shift, rc.SMALL_BOX, offsets, items, real, ints, width, height,
                                         mode, float(near), float(far), np.float32(empty_value), out,
                                         np.empty(width << shift, np.float32), np.empty(1 << shift, np.int64),
                                         np.empty(1 << shift, np.int64)), range(stride))
