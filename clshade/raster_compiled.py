"""The rasterizer's compiled back end (numba): setup, span scan, depth test
and G-buffer write, bit for bit what clshade.raster's numpy code computes.

clshade.raster keeps the front end that both back ends share (the clip-space
projection, a BLAS matrix product whose rounding a loop need not reproduce;
outcodes; the hidden-face mask; near-plane and guard-band clipping; window
coordinates) and calls `scan` here with its results.

How (three kernels, each compiled with nogil so a thread pool runs them in
parallel; every float64 operation is the numpy code's, in its order, and
fastmath stays off so no multiply-add is fused):
1. setup_triangles: per triangle (the simple faces, then the clipped pieces)
   the edge functions, pixel box, rows that can hold pixels, depth plane and
   barycentric weights (raster._setup, _span_bounds, _barycentric_weights).
2. bin_triangles: one counting pass and a prefix sum give each band of
   BAND_ROWS image rows the triangles reaching it, in ascending order.
3. scan_bands: each band owns its pixels: it scans its triangles' spans on
   its rows (raster._spans), keeps the smallest (depth, face id) per pixel
   in band-sized buffers, then writes face id, material id, depth and the
   planes straight into the G-buffer arrays.  The result does not depend on
   which thread runs which band, nor on how many threads there are.

Compiled functions are cached on disk (numba's cache: __pycache__ beside
this file, or the user-wide cache directory where that is not writable;
NUMBA_CACHE_DIR overrides both).
"""
from __future__ import annotations

import numba
import numpy as np

SUBPIXEL = 256          # as clshade.raster.SUBPIXEL (fixed-point steps per pixel)
BAND_ROWS = 16          # image rows per band: one task; its buffers stay in cache

# Columns of the float64 setup record of a triangle (setup_triangles).
_E0, _SX, _SY = 0, 3, 6         # edge functions at the box's first pixel centre (minus the bias), steps per pixel
_Z0, _ZX, _ZY = 9, 10, 11       # NDC depth plane at the box's first pixel centre, steps per pixel
_EIMG, _QS = 12, 15             # E_i at image pixel (0, 0) with the bias; 1 / (w_i A)
N_REAL = 18
# Columns of the int64 record: box's first column and row, width, first local row that can hold pixels, rows.
_X0, _Y0, _BW, _R0, _NR = 0, 1, 2, 3, 4
N_INT = 5

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


@_jit
def setup_triangles(lo, hi, win_x, win_y, win_inv_w, win_z, faces, simple,
                    piece_x, piece_y, piece_inv_w, piece_z, piece_face, width, height,
                    real, ints, tri_face):
    """Set up triangles lo..hi-1: index t < S is face simple[t], projected
    as it is (corners from the vertex window arrays win_*: (V,) float64, and
    faces (F, 3) int32); t >= S is clipped piece t - S (piece_*: (Q, 3)
    float64, piece_face (Q,) int32).  Writes real[t] (N_REAL float64), ints[t]
    (N_INT int64; width 0 or no rows: the triangle covers nothing) and
    tri_face[t] (int32 face id)."""
    n_simple = simple.shape[0]
    half = SUBPIXEL // 2
    X = np.empty(3)
    Y = np.empty(3)
    iw = np.empty(3)
    z = np.empty(3)
    bias = np.empty(3)
    for t in range(lo, hi):
        if t < n_simple:
            f = simple[t]
            for i in range(3):
                v = faces[f, i]
                X[i] = win_x[v]
                Y[i] = win_y[v]
                iw[i] = win_inv_w[v]
                z[i] = win_z[v]
        else:
            p = t - n_simple
            f = piece_face[p]
            for i in range(3):
                X[i] = piece_x[p, i]
                Y[i] = piece_y[p, i]
                iw[i] = piece_inv_w[p, i]
                z[i] = piece_z[p, i]
        tri_face[t] = f
        # raster._setup: every fixed-point quantity is an integer below 2**53 (exact)
        area = (X[1] - X[0]) * (Y[2] - Y[0]) - (Y[1] - Y[0]) * (X[2] - X[0])
        sign = 1.0 if area > 0 else -1.0
        x0 = max(np.ceil((min(min(X[0], X[1]), X[2]) - half) / SUBPIXEL), 0.0)
        x1 = min(np.floor((max(max(X[0], X[1]), X[2]) - half) / SUBPIXEL), width - 1.0)
        y0 = max(np.ceil((min(min(Y[0], Y[1]), Y[2]) - half) / SUBPIXEL), 0.0)
        y1 = min(np.floor((max(max(Y[0], Y[1]), Y[2]) - half) / SUBPIXEL), height - 1.0)
        empty = area == 0 or x1 < x0 or y1 < y0
        bh = 0.0 if empty else y1 - y0 + 1
        ox = x0 * SUBPIXEL + half
        oy = y0 * SUBPIXEL + half
        r = real[t]
        for i in range(3):
            a = (i + 1) % 3
            b = (i + 2) % 3
            dx = (X[b] - X[a]) * sign
            dy = (Y[b] - Y[a]) * sign
            bias[i] = 0.0 if (dy < 0 or (dy == 0 and dx > 0)) else 1.0     # top-left rule
            r[_E0 + i] = dy * (X[a] - ox) - dx * (Y[a] - oy) - bias[i]
            r[_SX + i] = -dy * SUBPIXEL
            r[_SY + i] = dx * SUBPIXEL
            # raster._barycentric_weights: E_i at image pixel (0, 0)
            r[_EIMG + i] = r[_E0 + i] + bias[i] - r[_SX + i] * x0 - r[_SY + i] * y0
        area = abs(area)
        inv_area = 1.0 / area
        # depth plane z = sum_i E_i z_i / A, in raster._setup's order of operations
        r[_Z0] = ((r[_E0] + bias[0]) * z[0] + (r[_E0 + 1] + bias[1]) * z[1]
                  + (r[_E0 + 2] + bias[2]) * z[2]) * inv_area
        r[_ZX] = (r[_SX] * z[0] + r[_SX + 1] * z[1] + r[_SX + 2] * z[2]) * inv_area
        r[_ZY] = (r[_SY] * z[0] + r[_SY + 1] * z[1] + r[_SY + 2] * z[2]) * inv_area
        for i in range(3):
            r[_QS + i] = iw[i] / area
        # raster._span_bounds: horizontal edges bound whole rows
        first = 0.0
        last = bh - 1.0
        for i in range(3):
            sx = r[_SX + i]
            sy = r[_SY + i]
            if sx == 0:
                if sy > 0:
                    first = max(first, -np.floor(r[_E0 + i] / sy))
                elif sy < 0:
                    last = min(last, np.floor(r[_E0 + i] / -sy))
        n_rows = max(last - first + 1, 0.0)
        s = ints[t]
        s[_X0] = np.int64(x0)
        s[_Y0] = np.int64(y0)
        s[_BW] = 0 if empty else np.int64(x1 - x0 + 1)
        s[_R0] = np.int64(first)
        s[_NR] = np.int64(n_rows) if not empty else 0


@_jit
def bin_triangles(ints, height, band_rows):
    """Bands of band_rows image rows and the triangles reaching each:
    (offsets (B + 1,) int64, items (N,) int32): band b's triangles are
    items[offsets[b]:offsets[b + 1]], ascending.  One counting pass, a prefix
    sum, one filling pass."""
    n_bands = (height + band_rows - 1) // band_rows
    offsets = np.zeros(n_bands + 1, np.int64)
    n = ints.shape[0]
    for t in range(n):
        if ints[t, _BW] > 0 and ints[t, _NR] > 0:
            g0 = ints[t, _Y0] + ints[t, _R0]
            g1 = g0 + ints[t, _NR] - 1
            for b in range(g0 // band_rows, g1 // band_rows + 1):
                offsets[b + 1] += 1
    for b in range(n_bands):
        offsets[b + 1] += offsets[b]
    fill = offsets[:-1].copy()
    items = np.empty(offsets[n_bands], np.int32)
    for t in range(n):
        if ints[t, _BW] > 0 and ints[t, _NR] > 0:
            g0 = ints[t, _Y0] + ints[t, _R0]
            g1 = g0 + ints[t, _NR] - 1
            for b in range(g0 // band_rows, g1 // band_rows + 1):
                items[fill[b]] = t
                fill[b] += 1
    return offsets, items


@_jit
def scan_bands(start, stride, band_rows, offsets, items, real, ints, tri_face, n_simple, piece_bary,
               face_material, width, height, face_id, material_id, depth,
               want_bary, bary, want_attributes, position, normal, faces, vertex_position, vertex_normal):
    """Rasterize bands start, start + stride, ... (see bin_triangles) into the
    G-buffer arrays: face_id, material_id (H, W) int32, depth (H, W) float32,
    and when want_bary the barycentric planes bary (3, H, W), when
    want_attributes also position and normal (3, H, W), interpolated in
    their dtype from vertex_position, vertex_normal (V, 3) (bary's dtype)
    and faces (F, 3) int32.  Every pixel of the bands is written (empty: -1,
    -1, 1 and zero planes).

    real, ints, tri_face: setup_triangles' records; triangles t >= n_simple
    are clipped pieces whose corners have the original face's barycentrics
    piece_bary[t - n_simple] (3, 3) float64."""
    n_bands = offsets.shape[0] - 1
    best_depth = np.empty(band_rows * width, np.float32)
    best_face = np.empty(band_rows * width, np.int32)
    best_tri = np.empty(band_rows * width, np.int32)
    for band in range(start, n_bands, stride):
        gy0 = band * band_rows
        gy1 = min(gy0 + band_rows, height) - 1
        n_pix = (gy1 - gy0 + 1) * width
        best_depth[:n_pix] = np.inf
        best_face[:n_pix] = 2147483647
        best_tri[:n_pix] = -1
        for j in range(offsets[band], offsets[band + 1]):
            t = items[j]
            r = real[t]
            x0 = ints[t, _X0]
            y0 = ints[t, _Y0]
            face = tri_face[t]
            row_a = max(ints[t, _R0], gy0 - y0)
            row_b = min(ints[t, _R0] + ints[t, _NR] - 1, gy1 - y0)
            for row in range(row_a, row_b + 1):
                # raster._spans: the covered local columns of this row, exactly
                row_f = np.float64(row)
                lo = 0.0
                hi = ints[t, _BW] - 1.0
                for i in range(3):
                    sx = r[_SX + i]
                    f = np.floor((r[_E0 + i] + r[_SY + i] * row_f) / (abs(sx) if sx != 0 else 1.0))
                    if sx > 0:
                        lo = max(lo, -f)
                    elif sx < 0:
                        hi = min(hi, f)
                if lo > hi:
                    continue
                # raster._fragments: depth at the span's first pixel, then along it
                z_first = (r[_Z0] + r[_ZY] * row_f) + r[_ZX] * lo
                first = np.int64(lo)
                base = (y0 + row - gy0) * width + x0
                for c in range(first, np.int64(hi) + 1):
                    zc = z_first + r[_ZX] * np.float64(c - first)
                    if zc >= -1.0 and zc <= 1.0:
                        d = np.float32((zc + 1.0) * 0.5)
                        k = base + c
                        # the smallest (depth, face id) wins: raster's depth key
                        if d < best_depth[k] or (d == best_depth[k] and face < best_face[k]):
                            best_depth[k] = d
                            best_face[k] = face
                            best_tri[k] = t
        for y in range(gy0, gy1 + 1):
            for x in range(width):
                k = (y - gy0) * width + x
                t = best_tri[k]
                if t < 0:
                    face_id[y, x] = -1
                    material_id[y, x] = -1
                    depth[y, x] = 1.0
                    if want_bary:
                        for i in range(3):
                            bary[i, y, x] = 0.0
                        if want_attributes:
                            for i in range(3):
                                position[i, y, x] = 0.0
                                normal[i, y, x] = 0.0
                    continue
                face = best_face[k]
                face_id[y, x] = face
                material_id[y, x] = face_material[face]
                depth[y, x] = best_depth[k]
                if not want_bary:
                    continue
                # raster._write_winners: perspective-correct barycentrics, mapped to the original face
                r = real[t]
                px = np.float64(x)
                py = np.float64(y)
                q0 = ((r[_EIMG] + r[_SX] * px) + r[_SY] * py) * r[_QS]
                q1 = ((r[_EIMG + 1] + r[_SX + 1] * px) + r[_SY + 1] * py) * r[_QS + 1]
                q2 = ((r[_EIMG + 2] + r[_SX + 2] * px) + r[_SY + 2] * py) * r[_QS + 2]
                total = (q0 + q1) + q2
                b0 = q0 / total
                b1 = q1 / total
                b2 = q2 / total
                if t >= n_simple:
                    # np.einsum("ni,nij->nj"): a sum from zero, corner by corner
                    m = piece_bary[t - n_simple]
                    c0 = ((0.0 + b0 * m[0, 0]) + b1 * m[1, 0]) + b2 * m[2, 0]
                    c1 = ((0.0 + b0 * m[0, 1]) + b1 * m[1, 1]) + b2 * m[2, 1]
                    c2 = ((0.0 + b0 * m[0, 2]) + b1 * m[1, 2]) + b2 * m[2, 2]
                    b0, b1, b2 = c0, c1, c2
                # stored rounded to the planes' dtype; the attributes are interpolated from those
                bary[0, y, x] = b0
                bary[1, y, x] = b1
                bary[2, y, x] = b2
                if want_attributes:
                    w0 = bary[0, y, x]
                    w1 = bary[1, y, x]
                    w2 = bary[2, y, x]
                    v0 = faces[face, 0]
                    v1 = faces[face, 1]
                    v2 = faces[face, 2]
                    for i in range(3):
                        position[i, y, x] = (vertex_position[v0, i] * w0 + vertex_position[v1, i] * w1) \
                            + vertex_position[v2, i] * w2
                        normal[i, y, x] = (vertex_normal[v0, i] * w0 + vertex_normal[v1, i] * w1) \
                            + vertex_normal[v2, i] * w2


def scan(window, faces, simple, pieces, face_material, width, height, out, vertex_attributes, map_tasks,
         n_tasks):
    """Rasterize into the G-buffer arrays `out`.

    window: the vertices' (X, Y, inv_w, z), (V,) float64 each (raster._project);
    faces: (F, 3) int32; simple: (S,) int32 faces projected as they are;
    pieces: (window, face, bary) of the clipped pieces: (X, Y, inv_w, z)
    (Q, 3) float64 each, (Q,) int32 original face ids, (Q, 3, 3) float64
    corner barycentrics; face_material: (F,) int32.
    out: face_id, material_id (H, W) int32, depth (H, W) float32, bary,
    position, normal ((3, H, W), one float dtype; bary None: none made;
    position None: no attributes made).  vertex_attributes: (positions,
    normals) (V, 3) in that dtype, or None.
    map_tasks(fn, items): runs fn over items (on a thread pool or not);
    n_tasks: how many pieces of work to make of each pass."""
    (piece_x, piece_y, piece_inv_w, piece_z), piece_face, piece_bary = pieces
    n_simple = simple.shape[0]
    n_tri = n_simple + piece_face.shape[0]
    real = np.empty((n_tri, N_REAL))
    ints = np.empty((n_tri, N_INT), np.int64)
    tri_face = np.empty(n_tri, np.int32)
    step = max(1, -(-n_tri // n_tasks))
    args = (*window, faces, simple, piece_x, piece_y, piece_inv_w, piece_z, piece_face, width, height,
            real, ints, tri_face)
    map_tasks(lambda lo: setup_triangles(lo, min(lo + step, n_tri), *args), range(0, n_tri, step))
    offsets, items = bin_triangles(ints, height, BAND_ROWS)
    bary = out["bary"]
    dtype = np.float32 if bary is None else bary.dtype
    dummy = np.zeros((3, 1, 1), dtype)
    position = out["position"]
    vertex_position, vertex_normal = vertex_attributes if vertex_attributes is not None else \
        (np.zeros((1, 3), dtype),) * 2
    n_bands = offsets.shape[0] - 1
    stride = max(1, min(n_tasks, n_bands))
    map_tasks(lambda start: scan_bands(
        start, stride, BAND_ROWS, offsets, items, real, ints, tri_face, n_simple, piece_bary, face_material,
        width, height, out["face_id"], out["material_id"], out["depth"],
        bary is not None, dummy if bary is None else bary,
        position is not None, dummy if position is None else position, dummy if position is None else out["normal"],
        faces, vertex_position, vertex_normal), range(stride))
