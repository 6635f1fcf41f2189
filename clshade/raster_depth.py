"""Depth-only rasterization (shadow maps): clshade.raster_compiled's
projection, classification, clipping and binning, then a scan that keeps
only each pixel's nearest depth.

A shadow map needs the depth of the nearest surface per texel and nothing
else: no face id, material id or barycentrics.  depth_map runs the same
steps 1-2 as raster_compiled.scan (raster_compiled.band_lists and
BandLists: project_window, bin_faces, the near-plane and guard-band
clipping through clshade.raster's numpy clipping, bin_pieces,
fill_band_items) and then scan_depth_bands, both on each thread;
scan_depth_bands sets up each band's triangles with raster_compiled.scan_bands'
operations (the same fixed-point corners, top-left rule and depth plane),
covers the same pixels and computes the same float32 window depth at
each, in the same order of operations.  The full rasterizer keeps the
smallest (depth, face id) per pixel, whose depth is the smallest depth:
so a pixel's depth here is bit for bit the G-buffer's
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
def scan_depth_bands(next_band, band_shift, small_box, offsets, items, n_faces, faces, win,
                     piece_x, piece_y, piece_z, width, height, mode, near, far, empty_value, out, extent,
                     best, row_lo, row_hi):
    """Rasterize bands of the triangles binned by
    raster_compiled.bin_faces / bin_pieces / fill_band_items (band b's are
    items[offsets[b]:offsets[b + 1]]: t < n_faces is face t, its corners'
    window coordinates win[faces[t]] (win (V, 4) float64, faces (F, 3)
    int32); t >= n_faces is clipped piece t - n_faces (piece_x, piece_y,
    piece_z (Q, 3) float64)) into out (H, W) float32, every pixel of the
    bands written, taking the bands one at a time from the counter
    next_band (1,) int64 shared with the other threads running this
    function, as raster_compiled.scan_bands does, until none is left.
    Each triangle is set up here, in every band it reaches, SETUP_LANES
    at a time (raster_compiled._setup_lanes), with
    raster_compiled.scan_bands' operations in its order (edge
    functions, box, rows, depth plane: nothing of the barycentrics), then
    scanned as there:

    - mode WINDOW: the smallest float32 window depth (z_ndc + 1) / 2 of the
      fragments (raster_compiled.scan_bands' depth), +inf where none;
    - mode PERSPECTIVE / ORTHOGRAPHIC: that depth d as distance along the
      axis of a perspective / orthographic map with planes near, far
      (float64: far n / (far - d (far - n)), or n + d (far - n)), rounded to
      float32; empty_value where no fragment.

    extent (H, 2) int32 gets each row's first and last column that may
    hold a fragment (every other texel of the row is empty; last < first:
    none).  Scratch: best (float32, 2**band_shift * W entries), row_lo, row_hi
    (int64, 2**band_shift entries).  best holds +inf between bands: only
    the columns triangles reached in a row (row_lo..row_hi, their boxes) are
    read out and reset, and the rest of the row is written empty at once
    (a shadow map is mostly empty)."""
    n_bands = offsets.shape[0] - 1
    band_rows = 1 << band_shift
    span = far - near
    fn = far * near
    empty_window = np.float32(np.inf)
    # the narrow path's covered pixels of one triangle: local row << 8 | column
    cand_at = np.empty(band_rows * small_box, np.int64)
    lanes = np.empty(rc._LANE_FIELDS * rc.SETUP_LANES)
    last_listed = offsets[n_bands] - 1
    best[:] = np.inf
    while True:
        band = rc._fetch_add(next_band, 0, 1)
        if band >= n_bands:
            break
        gy0 = band << band_shift
        gy1 = min(gy0 + band_rows, height) - 1
        row_lo[:] = width
        row_hi[:] = -1
        first_item = offsets[band]
        last_item = offsets[band + 1] - 1
        for j in range(first_item, last_item + 1):
            lane = (j - first_item) & (rc.SETUP_LANES - 1)
            if lane == 0:
                # scan_bands' setups, SETUP_LANES triangles at a time (no 1 / w: the weights' scales
                # are left unused)
                rc._gather_lanes(lanes, items, j, last_item, n_faces, faces, win, piece_x, piece_y, piece_z,
                                 piece_z)
                rc._setup_lanes(lanes, width, height, gy0, gy1)
            # scan_bands' prefetches: face rows, then the corners' window coordinates, for the next
            # lanes (written out here too: as an inlined helper given the arrays, scan_bands
            # measured 10% slower)
            ahead = items[np.uint64(min(j + rc.SETUP_LANES + rc.PREFETCH_FACES, last_listed))]
            if ahead < n_faces:
                rc._prefetch(faces, 3 * ahead)
            ahead = items[np.uint64(min(j + rc.SETUP_LANES, last_listed))]
            if ahead < n_faces:
                ahead = np.uint64(ahead)
                rc._prefetch(win, 4 * faces[ahead, 0])
                rc._prefetch(win, 4 * faces[ahead, 1])
                rc._prefetch(win, 4 * faces[ahead, 2])
            row_a = int(lanes[rc._L_ROW_A * rc.SETUP_LANES + lane])
            row_b = int(lanes[rc._L_ROW_B * rc.SETUP_LANES + lane])
            if row_a > row_b:
                continue
            (x0, y0, bw, e0, bias0, sx0, sy0, e1, bias1, sx1, sy1, e2, bias2, sx2, sy2, z0, zx, zy, _, _,
             _) = rc._lane_setup(lanes, lane)
            for row in range(row_a, row_b + 1):         # the box's columns, as far as the rows go
                r = y0 + row - gy0
                row_lo[r] = min(row_lo[r], x0)
                row_hi[r] = max(row_hi[r], x0 + bw - 1)
            if bw <= small_box:
                # scan_bands' narrow boxes: every pixel of the box tested without branches, in one
                # loop row after row (covered ones appended to a short list), then the depth test
                # on the covered ones, each row's span starting at its first in the list.  Written
                # out in both (an inlined helper given cand_at made scan_bands 1.015-1.033x slower:
                # numba's reference counting of the array on every triangle)
                n_cand = 0
                row = row_a
                row_f = float(row_a)
                m0 = e0 + sy0 * row_f
                m1 = e1 + sy1 * row_f
                m2 = e2 + sy2 * row_f
                back = float(bw - 1)
                jump0 = sy0 - sx0 * back
                jump1 = sy1 - sx1 * back
                jump2 = sy2 - sx2 * back
                c = 0
                for _ in range((row_b - row_a + 1) * bw):
                    covered = min(min(m0, m1), m2) >= 0
                    cand_at[n_cand] = (row << 8) | c
                    n_cand += covered
                    c += 1
                    wrap = c == bw
                    m0 += jump0 if wrap else sx0
                    m1 += jump1 if wrap else sx1
                    m2 += jump2 if wrap else sx2
                    row += wrap
                    c = 0 if wrap else c
                row_seen = -1
                first = 0
                for i in range(n_cand):
                    at = cand_at[i]
                    row = at >> 8
                    c = at & 255
                    first = c if row != row_seen else first
                    row_seen = row
                    row_f = float(row)
                    zc = ((z0 + zy * row_f) + zx * float(first)) + zx * float(c - first)
                    if zc >= -1.0 and zc <= 1.0:
                        dz = np.float32((zc + 1.0) * 0.5)
                        k = np.uint64((y0 + row - gy0) * width + x0 + c)
                        if dz < best[k]:
                            best[k] = dz
                continue
            last_col = bw - 1.0
            for row in range(row_a, row_b + 1):
                # raster._spans: the covered local columns of this row, exactly
                row_f = float(row)
                lo = 0.0
                hi = last_col
                if sx0 != 0:
                    lo, hi = rc._clip_to_edge(e0 + sy0 * row_f, sx0, lo, hi)
                if sx1 != 0:
                    lo, hi = rc._clip_to_edge(e1 + sy1 * row_f, sx1, lo, hi)
                if sx2 != 0:
                    lo, hi = rc._clip_to_edge(e2 + sy2 * row_f, sx2, lo, hi)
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
            extent[y, 0] = lo
            extent[y, 1] = hi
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


@_jit
def block_bounds(depth, extent, empty_value, shift, radius, row_lo, row_hi, out):
    """Least and greatest texel of every block of a map, widened by radius
    texels on each side: out[by, bx] = (min, max) (float32) over the texels
    (x, y) of depth (S, S) float32 with x, y in [b 2**shift - radius,
    (b + 1) 2**shift + radius) clamped to the map, as a filter's taps are
    clamped (kernels/shadow.h).  extent (S, 2) int32: per row, the first and
    last column that may differ from empty_value (depth_map's), so only those
    are read.  Scratch: row_lo, row_hi (S, S >> shift) float32."""
    size = depth.shape[0]
    block = 1 << shift
    n_blocks = size >> shift
    for y in range(size):
        lo = extent[y, 0]
        hi = extent[y, 1]
        if hi < lo:                         # an empty row (most of a map's)
            row_lo[y, :] = empty_value
            row_hi[y, :] = empty_value
            continue
        for b in range(n_blocks):
            x0 = max(b * block - radius, 0)
            x1 = min((b + 1) * block + radius, size) - 1
            least = np.float32(np.inf)
            most = np.float32(-np.inf)
            if x0 < lo or x1 > hi:          # some of its texels lie outside the row's extent: empty
                least = empty_value
                most = empty_value
            for x in range(max(x0, lo), min(x1, hi) + 1):
                d = depth[y, x]
                least = min(least, d)
                most = max(most, d)
            row_lo[y, b] = least
            row_hi[y, b] = most
    for by in range(n_blocks):
        y0 = max(by * block - radius, 0)
        y1 = min((by + 1) * block + radius, size) - 1
        for b in range(n_blocks):
            least = row_lo[y0, b]
            most = row_hi[y0, b]
            for y in range(y0 + 1, y1 + 1):
                least = min(least, row_lo[y, b])
                most = max(most, row_hi[y, b])
            out[by, b, 0] = least
            out[by, b, 1] = most


def depth_map(vertices, projection, faces, hidden, width, height, out, mode=WINDOW, near=0.0, far=1.0,
              empty_value=np.inf, threads=None, extent=None) -> np.ndarray:
    """Rasterize depth only into out (H, W) float32 (scan_depth_bands'
    modes), and return it.

    vertices: (V, 3) float64 (the space projection starts from); projection:
    (4, 4) float64 to clip space; faces: (F, 3) int32; hidden: (F,) bool
    faces not to scan, or None; threads: as clshade.raster.rasterize's;
    extent: None, or (H, 2) int32 that gets each row's first and last
    column that may differ from empty_value (scan_depth_bands').
    Coverage, clipping and depth are clshade.raster.rasterize's."""
    from .raster import _clip_pieces, _map, _pool, _project, _thread_count
    if out.shape != (height, width) or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"depth_map: out must be a C-contiguous ({height}, {width}) float32 array")
    if extent is None:
        extent = np.empty((height, 2), np.int32)
    elif extent.shape != (height, 2) or extent.dtype != np.int32 or not extent.flags.c_contiguous:
        raise ValueError(f"depth_map: extent must be a C-contiguous ({height}, 2) int32 array")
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
            _scan_depth(vertices, projection, faces, hidden, width, height, clip_faces, out, extent, mode, near,
                        far, empty_value, lambda fn, items: _map(pool, fn, items), 1 if pool is None else threads,
                        buffers)
    finally:
        for buf in buffers:
            rc._SCRATCH.give(buf)
    return out


def _scan_depth(vertices, projection, faces, hidden, width, height, clip_faces, out, extent, mode, near, far,
                empty_value, map_tasks, n_threads, buffers):
    # raster_compiled's band lists, then the depth-only scan, on each thread
    lists = rc.BandLists(buffers, vertices, projection, faces, hidden, width, height)
    scan = (mode, float(near), float(far), np.float32(empty_value), out, extent)

    def task(go_on, piece_x, piece_y, piece_z):
        # as raster_compiled._scan's tasks: band_lists, then this thread's part of the scan
        if rc.band_lists(*lists.args(go_on)):
            scan_depth_bands(lists.sync[rc._BAND_NEXT:rc._BAND_NEXT + 1], lists.shift, rc.SMALL_BOX, lists.offsets,
                             lists.items, faces.shape[0], faces, lists.win, piece_x, piece_y, piece_z, width, height,
                             *scan, np.empty(width << lists.shift, np.float32), np.empty(1 << lists.shift, np.int64),
                             np.empty(1 << lists.shift, np.int64))

    def passes(go_on, piece_x, piece_y, piece_z):
        map_tasks(lambda _: task(go_on, piece_x, piece_y, piece_z), range(max(1, n_threads)))
    none = np.zeros((0, 3))
    passes(False, none, none, none)
    more = lists.go_on(buffers, clip_faces, map_tasks, n_threads)
    if more is not None:
        pieces, = more
        piece_x, piece_y, _, piece_z = (none,) * 4 if pieces is None else pieces[0]
        passes(True, piece_x, piece_y, piece_z)
