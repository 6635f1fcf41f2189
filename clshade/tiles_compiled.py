"""Compiled (numba) tile light lists: clshade.culling.tile_boxes and the
sphere-against-box tests of clshade.culling.tile_light_lists, with the same
float64 operations in the same order (fastmath off), so the lists are the
numpy code's, entry for entry (tests/test_tiles_compiled.py).  The numpy
code stays as the reference and the fallback: `kernels()` is None where
numba cannot be imported or cannot compile, and culling then runs it.

Why: at 1920x1080 the numpy boxes (a temporary per coordinate and per
reduction over 2M pixels) took 15-25 ms of a tiled frame, and the per
super-tile loop over the lights another 40 ms at 1024 lights; compiled,
the boxes are one pass over the covered pixels and the tests one loop per
super-tile and tile.
"""
from __future__ import annotations

import threading
from typing import NamedTuple

import numpy as np

from .rows_compiled import compiled_once

_LOCK = threading.Lock()
_STATE: dict = {}


def _build():
    import numba

    # The inline helpers are module globals, not locals of this function: numba's
    # cache key for a function includes the pickled contents of its closure cells,
    # and a dispatcher in a cell pickles differently in every process, so the
    # kernels closing over local helpers were compiled again (about 1.9 s) in
    # every process's first tiled frame.  Globals are not part of the key.
    global _empty_boxes, _merge_box, _hits
    jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")

    @numba.njit(inline="always")
    def _empty_boxes(lo, hi, used, first, end):
        # tiles first..end-1 with no covered pixel yet: +inf / -inf boxes
        for t in range(first, end):
            used[t] = False
            for c in range(3):
                lo[t, c] = np.inf
                hi[t, c] = -np.inf

    @numba.njit(inline="always")
    def _merge_box(lo, hi, used, t, l0, l1, l2, h0, h1, h2):
        # a row's part of tile t (its smallest and largest coordinates) into the tile's box
        used[t] = True
        lo[t, 0] = l0 if l0 < lo[t, 0] else lo[t, 0]
        lo[t, 1] = l1 if l1 < lo[t, 1] else lo[t, 1]
        lo[t, 2] = l2 if l2 < lo[t, 2] else lo[t, 2]
        hi[t, 0] = h0 if h0 > hi[t, 0] else hi[t, 0]
        hi[t, 1] = h1 if h1 > hi[t, 1] else hi[t, 1]
        hi[t, 2] = h2 if h2 > hi[t, 2] else hi[t, 2]

    @jit
    def tile_boxes(planes, covered, tile, zero, lo, hi, used):
        """planes (3, H, W) float32 or float64 (eye-space positions),
        covered (H, W) bool, zero (1,) of the planes' dtype -> lo, hi
        (T, 3) float64 and used (T,) bool, T tiles of tile x tile pixels in
        row-major order: each tile's smallest and largest coordinates over
        its covered pixels (+inf and -inf where none).  culling.tile_boxes
        reduces position + 0 and position - 0 (0 at covered pixels): the same
        values, signed zeros included, are taken here."""
        h, w = covered.shape
        tx = (w + tile - 1) // tile
        z = zero[0]
        _empty_boxes(lo, hi, used, 0, lo.shape[0])
        for y in range(h):
            first = (y // tile) * tx
            # each tile's part of the row in registers, then merged into its box: no division
            # per pixel, and no chain of loads and stores through lo and hi
            for i in range(tx):
                x0 = i * tile
                any_here = False
                l0 = l1 = l2 = np.inf
                h0 = h1 = h2 = -np.inf
                for x in range(x0, min(x0 + tile, w)):
                    if covered[y, x]:
                        any_here = True
                        # np.minimum / np.maximum keep the running value unless the new one is
                        # smaller (larger); the values are finite, so no NaN rule is needed
                        v = planes[0, y, x] + z
                        l0 = v if v < l0 else l0
                        v = planes[1, y, x] + z
                        l1 = v if v < l1 else l1
                        v = planes[2, y, x] + z
                        l2 = v if v < l2 else l2
                        v = planes[0, y, x] - z
                        h0 = v if v > h0 else h0
                        v = planes[1, y, x] - z
                        h1 = v if v > h1 else h1
                        v = planes[2, y, x] - z
                        h2 = v if v > h2 else h2
                if any_here:
                    _merge_box(lo, hi, used, first + i, l0, l1, l2, h0, h1, h2)

    @jit
    def tile_boxes_interpolated(face_id, bary, faces, vertices, tile, lo, hi, used, first_row, end_row):
        """tile_boxes of the position planes a G-buffer would interpolate,
        without making them, for the tile rows first_row..end_row-1 (their
        entries of lo, hi (T, 3) float64 and used (T,) bool; other calls may
        do the other rows at the same time): face_id (H, W) int32, bary
        (3, H, W) and vertices (V, 3) in one float dtype, faces (F, 3) int32.
        Each covered pixel's position is (b0 v0 + b1 v1) + b2 v2 in that
        dtype, one rounded operation at a time (raster_compiled.interpolate_rows,
        the planes GBuffer.position_planes gives), then reduced as tile_boxes
        reduces position + 0 and position - 0."""
        h, w = face_id.shape
        tx = (w + tile - 1) // tile
        z = vertices[0, 0] - vertices[0, 0]     # a zero of the dtype (the vertices are finite)
        face = -1
        ax = ay = az = bx = by = bz = cx = cy = cz = z
        _empty_boxes(lo, hi, used, first_row * tx, min(end_row * tx, lo.shape[0]))
        for y in range(first_row * tile, min(end_row * tile, h)):
            first = (y // tile) * tx
            for i in range(tx):
                x0 = i * tile
                any_here = False
                l0 = l1 = l2 = np.inf
                h0 = h1 = h2 = -np.inf
                for x in range(x0, min(x0 + tile, w)):
                    f = face_id[y, x]
                    if f < 0:
                        continue
                    any_here = True
                    if f != face:
                        # neighbouring pixels mostly share a face: its corners stay in registers
                        face = f
                        a = faces[f, 0]
                        b = faces[f, 1]
                        c = faces[f, 2]
                        ax, ay, az = vertices[a, 0], vertices[a, 1], vertices[a, 2]
                        bx, by, bz = vertices[b, 0], vertices[b, 1], vertices[b, 2]
                        cx, cy, cz = vertices[c, 0], vertices[c, 1], vertices[c, 2]
                    w0 = bary[0, y, x]
                    w1 = bary[1, y, x]
                    w2 = bary[2, y, x]
                    p0 = (ax * w0 + bx * w1) + cx * w2
                    p1 = (ay * w0 + by * w1) + cy * w2
                    p2 = (az * w0 + bz * w1) + cz * w2
                    v = p0 + z
                    l0 = v if v < l0 else l0
                    v = p1 + z
                    l1 = v if v < l1 else l1
                    v = p2 + z
                    l2 = v if v < l2 else l2
                    v = p0 - z
                    h0 = v if v > h0 else h0
                    v = p1 - z
                    h1 = v if v > h1 else h1
                    v = p2 - z
                    h2 = v if v > h2 else h2
                if any_here:
                    _merge_box(lo, hi, used, first + i, l0, l1, l2, h0, h1, h2)

    @numba.njit(inline="always")
    def _hits(cx, cy, cz, reach2, lo0, lo1, lo2, hi0, hi1, hi2):
        # culling._sphere_hits_box: the gap per axis, their squares summed in axis order
        # (scalars: a helper given the arrays would pay numba's reference counting per call)
        g0 = max(lo0 - cx, 0.0) + max(cx - hi0, 0.0)
        g1 = max(lo1 - cy, 0.0) + max(cy - hi1, 0.0)
        g2 = max(lo2 - cz, 0.0) + max(cz - hi2, 0.0)
        return (g0 * g0 + g1 * g1) + g2 * g2 <= reach2

    @jit
    def light_lists(lo, hi, used, tx, ty, s_lo, s_hi, sx, super_size, centre, reach2, counts, tiles_out,
                    lights_out, fill):
        """The (tile, light) pairs of culling.tile_light_lists before its cone
        test: light l is listed for used tile t when its sphere (centre
        (n, 3), reach2 (n,): (range (1 + 1e-6))**2) reaches the box of t's
        super-tile (s_lo, s_hi (S, 3), sx super-tiles a row, super_size
        tiles a side) and t's own box (lo, hi (T, 3)).  With fill False,
        counts (T,) int64 gets each tile's count; with fill True the pairs go
        to tiles_out, lights_out (M,) int64 in (tile, light) order, tile t's
        from the prefix sum of counts on."""
        n = centre.shape[0]
        reached = np.empty(n, np.int64)
        start = np.zeros(lo.shape[0] + 1, np.int64)
        if fill:
            for t in range(lo.shape[0]):
                start[t + 1] = start[t] + counts[t]
        for s in range(s_lo.shape[0]):
            if not np.isfinite(s_lo[s, 0]):
                continue
            k = 0
            for l in range(n):
                if _hits(centre[l, 0], centre[l, 1], centre[l, 2], reach2[l],
                         s_lo[s, 0], s_lo[s, 1], s_lo[s, 2], s_hi[s, 0], s_hi[s, 1], s_hi[s, 2]):
                    reached[k] = l
                    k += 1
            if k == 0:
                continue
            sy_i = s // sx
            sx_i = s - sy_i * sx
            for oy in range(super_size):
                ty_i = sy_i * super_size + oy
                if ty_i >= ty:
                    break
                for ox in range(super_size):
                    tx_i = sx_i * super_size + ox
                    if tx_i >= tx:
                        break
                    t = ty_i * tx + tx_i
                    if not used[t]:
                        continue
                    m = start[t]
                    lo0, lo1, lo2 = lo[t, 0], lo[t, 1], lo[t, 2]
                    hi0, hi1, hi2 = hi[t, 0], hi[t, 1], hi[t, 2]
                    for j in range(k):
                        l = reached[j]
                        if _hits(centre[l, 0], centre[l, 1], centre[l, 2], reach2[l], lo0, lo1, lo2, hi0, hi1, hi2):
                            if fill:
                                tiles_out[m] = t
                                lights_out[m] = l
                            m += 1
                    if not fill:
                        counts[t] = m

    return Kernels(tile_boxes, tile_boxes_interpolated, light_lists)


class Kernels(NamedTuple):
    """The compiled passes (signatures as in _build)."""
    tile_boxes: object
    tile_boxes_interpolated: object
    light_lists: object


def kernels() -> Kernels | None:
    """The compiled passes, or None (after one warning per process) where
    numba cannot be imported or cannot compile them."""
    return compiled_once(_STATE, _LOCK, _build, "compiled tile light lists", "the same lists")
