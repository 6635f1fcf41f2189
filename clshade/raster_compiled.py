"""The rasterizer's compiled back end (numba): outcodes and window
coordinates, triangle setup, span scan, depth test and G-buffer write, bit
for bit what clshade.raster's numpy code computes.

clshade.raster keeps the front end both back ends share where bit identity
asks for it: the near-plane and guard-band clipping of the few faces that
need it (clshade.clip).  It calls `scan` here.  The clip-space product is
computed here, in clshade.transforms.apply_rows' order of operations (which
raster._clip_space uses), so both back ends get the same clip-space
vertices bit for bit.

The kernels are compiled with nogil.  Each repeats the numpy code's
float64 operations in its order (fastmath stays off, so no multiply-add is
fused).  `scan` runs steps 1-2 in one call of band_lists on each thread
(clshade.raster's pool and the caller's thread): the threads take each
step's work in chunks from atomic counters and wait for the step's end
there, with no return to Python between steps (except to clip faces, which
is numpy's code); each thread then goes on to step 3:
1. project_window: outcodes and window coordinates of the vertices
   (raster._clip_space, _frustum_codes, _project); the clip-space positions
   are kept (clip_space) only when some face is clipped.
2. bin_faces, bin_pieces: the faces to scan as they are and those to clip
   first (raster._classify, hidden faces skipped), and the bands of
   2**BAND_SHIFT image rows each triangle's pixel box reaches, counted per
   band; then fill_band_items: each band's triangles, in ascending order (a
   prefix sum over the counts says where each chunk of faces writes).
   Faces come first, as face ids; the clipped pieces after them.
3. scan_bands: each band owns its pixels.  It sets up each of its
   triangles (raster._setup, _span_bounds, _barycentric_weights: edge
   functions, box, rows, depth plane) from the window coordinates,
   SETUP_LANES triangles at a time in a loop LLVM vectorises, scans
   their spans on its rows (raster._spans), keeps the smallest
   (depth, face id) per pixel in band-sized buffers, then writes face id,
   material id, depth and the barycentric planes straight into the
   G-buffer arrays.  A triangle reaching several bands is set up in each:
   per-triangle records written once and read back cost more memory
   traffic than the repeated setup.  The result depends neither on which
   thread runs which band nor on how many threads there are: the threads
   take bands from one atomic counter as they go (a fixed set of bands per
   task left one thread busy 2.5 ms longer than the other in a 15 ms pass).
4. interpolate_rows (only when the position and normal planes are made
   now; compiled on first use): raster._interpolate_at.

clshade.raster_depth (shadow maps) runs steps 1-2 and its own depth-only
scan, with scan_bands' setup.

The per-vertex and per-face scratch arrays (about 50 bytes a vertex and
20 a face) come from a small pool kept between frames (_ScratchPool): first
touches of fresh memory cost more than the setup that fills it.

Compiled functions are cached on disk by numba: in __pycache__ beside this
file, or where that is not writable in the user-wide cache directory
(~/.cache/numba); NUMBA_CACHE_DIR overrides both.
"""
from __future__ import annotations

import math
import platform
import threading

import numba
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic

from .raster import (GUARD_BAND, OUT_BOTTOM, OUT_FAR, OUT_GUARD, OUT_LEFT, OUT_NEAR, OUT_RIGHT, OUT_TOP,
                     OUT_VOLUME, SUBPIXEL)

BAND_SHIFT = 4          # a band is 2**BAND_SHIFT image rows: the unit of work; its buffers stay in cache
SMALL_BOX = 8           # triangles at most this many pixels wide test each pixel of their box (no divisions);
                        # at most 255 (scan_bands packs columns into 8 bits)
ROW_BOX = 16            # vector rows: boxes at most this many pixels wide take a row at a time
ROW_LANES = 16          # the widest vector rows (_box_rows16): the band buffers' slack past the last pixel
MASKED_SPAN_LANES = 8   # pixels per _span_step8 (vector rows: wider boxes' spans)
SETUP_LANES = 32        # triangles set up at a time (_setup_lanes; a power of two)
PREFETCH_FACES = 32     # how many triangles past the next SETUP_LANES scan_bands asks for face rows
# bytes of scratch buffers kept between frames (_ScratchPool): enough for a 2M-triangle mesh's
SCRATCH_KEEP = 320 << 20

_jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")


def _compile_target_features() -> str:
    """The CPU features numba compiles for: NUMBA_CPU_FEATURES where set (a
    portable build), else the host's (LLVM's "+avx2,+avx512f,..." list)."""
    if numba.config.CPU_FEATURES:
        return numba.config.CPU_FEATURES
    if numba.config.CPU_NAME:               # a named CPU without a feature list: assume the least
        return ""
    try:
        import llvmlite.binding as llvm
        return llvm.get_host_cpu_features().flatten()
    except Exception:                       # pragma: no cover - llvmlite without the query
        return ""


# Boxes up to ROW_BOX wide a row at a time (_box_rows4/8/16), and wider boxes' spans eight
# pixels at a time with the last step masked (_span_step8), where stores can be masked by lane
# in hardware (AVX-512 with 256-bit forms).  On AMD Zen 4, paired calls in turns: boxes of at
# most 8 a row at a time took 0.74-0.91x the time of the pixel-by-pixel path on a 518k-triangle
# sphere at 1080p (0.74 when the host was quiet, 0.86-0.91 under load from elsewhere); rows up
# to 16 wide and the masked spans then took 0.90x the time of that on a 65k-triangle sphere
# filling the frame (boxes 8 to 23 pixels wide, spans of 3 or 4 pixels: the four-pixel span
# steps and the scalar loop after them, with its branch per pixel, had most of them).
# Without hardware masks the lanes would be stored as load, blend and store, which measured no
# faster (0.97-0.99x) than the pixel path, and AVX2's masked stores are slow on AMD's earlier
# cores: the pixel path and the four-pixel span steps stay there.
VECTOR_ROWS = all(f"+{flag}" in _compile_target_features().split(",") for flag in ("avx512f", "avx512vl"))


@intrinsic
def _prefetch(typingctx, array, index):
    """Ask the CPU to bring element `index` of a C-contiguous array (counted
    over its flat data, no bounds check: a prefetch never faults) into
    cache, for reading soon (LLVM's llvm.prefetch: read, keep in all
    levels, data cache)."""
    def codegen(context, builder, signature, args):
        data = context.make_array(signature.args[0])(context, builder, args[0]).data
        pointer = builder.bitcast(builder.gep(data, [args[1]]), ir.IntType(8).as_pointer())
        i32 = ir.IntType(32)
        prefetch = cgutils.get_or_insert_function(
            builder.module, ir.FunctionType(ir.VoidType(), [pointer.type, i32, i32, i32]), "llvm.prefetch.p0")
        builder.call(prefetch, [pointer, i32(0), i32(3), i32(1)])
        return context.get_dummy_value()
    return types.void(array, types.intp), codegen


_X86 = platform.machine().lower() in ("x86_64", "amd64", "i386", "i686")


def _counter_pointer(context, builder, signature, args):
    """A pointer to element args[1] of the C-contiguous int64 array args[0] (LLVM IR)."""
    data = context.make_array(signature.args[0])(context, builder, args[0]).data
    return builder.gep(data, [args[1]])


@intrinsic
def _fetch_add(typingctx, counters, index, value):
    """counters[index] before adding value to it (int64), atomically, with
    acquire and release ordering: what this thread wrote before is seen by a
    thread that reads the new count (_load_acquire), and what the threads
    that counted before wrote is seen here."""
    def codegen(context, builder, signature, args):
        pointer = _counter_pointer(context, builder, signature, args)
        return builder.atomic_rmw("add", pointer, args[2], "acq_rel")
    return types.int64(counters, types.intp, types.int64), codegen


@intrinsic
def _load_acquire(typingctx, counters, index):
    """counters[index] (int64), read atomically with acquire ordering: a
    fresh value on every call (a plain load in a waiting loop may be read
    once), and what was written before the value was stored is seen."""
    def codegen(context, builder, signature, args):
        return builder.load_atomic(_counter_pointer(context, builder, signature, args), "acquire", 8)
    return types.int64(counters, types.intp), codegen


@intrinsic
def _store_release(typingctx, counters, index, value):
    """counters[index] = value (int64), atomically with release ordering."""
    def codegen(context, builder, signature, args):
        builder.store_atomic(args[2], _counter_pointer(context, builder, signature, args), "release", 8)
        return context.get_dummy_value()
    return types.void(counters, types.intp, types.int64), codegen


@intrinsic
def _spin_pause(typingctx):
    """The CPU's spin-wait hint (x86 `pause`; none elsewhere): a waiting loop
    then leaves the core's other hardware thread most of its resources."""
    def codegen(context, builder, signature, args):
        if _X86:        # an intrinsic: numba's JIT has no assembler for inline asm
            pause = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), []),
                                                   "llvm.x86.sse2.pause")
            builder.call(pause, [])
        return context.get_dummy_value()
    return types.void(), codegen


_SPAN_LANES = 4        # pixels per _span_step (AVX2: four float64 lanes a register)


def _broadcast(builder, value, vector_type):
    """A vector of vector_type with value in every lane (LLVM IR)."""
    undef = ir.Constant(vector_type, ir.Undefined)
    lane0 = builder.insert_element(undef, value, ir.IntType(32)(0))
    return builder.shuffle_vector(lane0, undef, ir.Constant(ir.VectorType(ir.IntType(32), vector_type.count),
                                                             [0] * vector_type.count))


def _load_kept(builder, pointer, align):
    """Load the vector at pointer (aligned to `align` bytes) through a copy of the pointer that
    LLVM cannot see through (an empty inline asm), for a store(select(win, new, old), pointer):
    where it sees that `old` was loaded from the same address it folds the three into a
    masked store, which on AMD's Zen 3 cores is slower than the plain load, blend and store
    kept this way (a first version of _span_step measured 1.12x slower than the scalar loop
    with masked stores)."""
    opaque = builder.asm(ir.FunctionType(pointer.type, [pointer.type]), "", "=r,0", [pointer], False)
    return builder.load(opaque, align=align)


def _lane_pointer(context, builder, signature, args, i, element, offset, lanes):
    """A pointer to `lanes` elements of type `element` at flat index offset of
    array argument i of an intrinsic (LLVM IR)."""
    data = context.make_array(signature.args[i])(context, builder, args[i]).data
    return builder.bitcast(builder.gep(data, [offset]), ir.VectorType(element, lanes).as_pointer())


def _depth_wins(builder, z, old_depth, faces, old_face):
    """The scalar loop's depth test, lane by lane (LLVM IR): z, the lanes' NDC
    depths (float64 vector); old_depth, old_face the band buffers' values
    (float32, int32 vectors); faces the triangle's id in every lane.  Returns
    (dz, wins): the depth to store, float32((z + 1) / 2), and the lanes where
    z lies in [-1, 1] and (dz, face) is below (old_depth, old_face)."""
    vector_type = z.type

    def constant(x):
        return ir.Constant(vector_type, [x] * vector_type.count)
    inside = builder.and_(builder.fcmp_ordered(">=", z, constant(-1.0)), builder.fcmp_ordered("<=", z, constant(1.0)))
    dz = builder.fptrunc(builder.fmul(builder.fadd(z, constant(1.0)), constant(0.5)),
                         ir.VectorType(ir.FloatType(), vector_type.count))
    nearer = builder.or_(builder.fcmp_ordered("<", dz, old_depth),
                         builder.and_(builder.fcmp_ordered("==", dz, old_depth),
                                      builder.icmp_signed("<", faces, old_face)))
    return dz, builder.and_(inside, nearer)


def _step_buffers_typed(best_depth, best_face, best_slot, best_q) -> bool:
    """Whether the band buffers have the types the vector steps' loads and stores assume."""
    buffers = ((best_depth, types.float32, 1), (best_face, types.int32, 1), (best_slot, types.int32, 1),
               (best_q, types.float64, 2))
    return all(isinstance(a, types.Array) and a.layout == "C" and a.dtype == d and a.ndim == n for a, d, n in buffers)


@intrinsic
def _span_step(typingctx, best_depth, best_face, best_slot, best_q, k, z_first, zx, t0, face, slot, want_bary,
               m0, sx0, ws0, m1, sx1, ws1, m2, sx2, ws2, c0):
    """scan_bands' depth test for _SPAN_LANES pixels of one span at once: band buffer entries
    k + j (j < _SPAN_LANES; best_depth (P,) float32, best_face, best_slot (P,) int32, best_q
    (3, P) float64, all C-contiguous), the pixels at local column c0 + j (float64), t0 + j
    pixels from the span's first (float64, depth z_first there, zx per pixel).  The same
    operations as the scalar loop, lane by lane: depth z_first + zx (t0 + j), inside [-1, 1],
    then (float32((z + 1) / 2), face) against the buffers' (depth, face); where it wins, depth,
    face (int32) and slot (int32) are stored and, when want_bary, the weights
    q_i = (m_i + sx_i (c0 + j)) ws_i.  Every lane is stored, as select(win, new, old) (no
    branch per pixel).  The weights are stored without reading the old ones where the
    triangle now holds all the lanes (lanes it won in an earlier step get the same values
    again), which is nearly always: the old weights' lines are mostly not in cache."""
    if not _step_buffers_typed(best_depth, best_face, best_slot, best_q):
        return None             # a typing error otherwise
    sig = types.void(best_depth, best_face, best_slot, best_q, types.intp, types.float64, types.float64,
                     types.float64, types.int32, types.int32, types.boolean, *([types.float64] * 10))

    def codegen(context, builder, signature, args):
        (a_depth, a_face, a_slot, a_q, k_, z_first_, zx_, t0_, face_, slot_, want_bary_,
         m0_, sx0_, ws0_, m1_, sx1_, ws1_, m2_, sx2_, ws2_, c0_) = args
        lanes = _SPAN_LANES
        f32, f64, i32, i64 = ir.FloatType(), ir.DoubleType(), ir.IntType(32), ir.IntType(64)
        v_f64, v_i32 = ir.VectorType(f64, lanes), ir.VectorType(i32, lanes)

        def vector_pointer(i, element, offset):
            return _lane_pointer(context, builder, signature, args, i, element, offset, lanes)

        def splat(x, vector_type=v_f64):
            return _broadcast(builder, x, vector_type)
        lane = ir.Constant(v_f64, [float(j) for j in range(lanes)])
        z = builder.fadd(splat(z_first_), builder.fmul(splat(zx_), builder.fadd(splat(t0_), lane)))
        p_depth, p_face, p_slot = vector_pointer(0, f32, k_), vector_pointer(1, i32, k_), vector_pointer(2, i32, k_)
        # element alignment only: a span starts at any pixel
        old_depth, old_face, old_slot = (_load_kept(builder, p, 4) for p in (p_depth, p_face, p_slot))
        faces, slots = splat(face_, v_i32), splat(slot_, v_i32)
        dz, win = _depth_wins(builder, z, old_depth, faces, old_face)
        new_face, new_slot = builder.select(win, faces, old_face), builder.select(win, slots, old_slot)
        builder.store(builder.select(win, dz, old_depth), p_depth, align=4)
        builder.store(new_face, p_face, align=4)
        builder.store(new_slot, p_slot, align=4)
        with builder.if_then(builder.icmp_unsigned("!=", want_bary_, ir.Constant(want_bary_.type, 0))):
            q = context.make_array(signature.args[3])(context, builder, a_q)
            plane = cgutils.unpack_tuple(builder, q.shape, 2)[1]
            column = builder.fadd(splat(c0_), lane)
            weights, pointers = [], []
            for i, (m, sx, ws) in enumerate(((m0_, sx0_, ws0_), (m1_, sx1_, ws1_), (m2_, sx2_, ws2_))):
                weights.append(builder.fmul(builder.fadd(splat(m), builder.fmul(splat(sx), column)), splat(ws)))
                pointers.append(builder.bitcast(builder.gep(q.data, [builder.add(builder.mul(plane, i64(i)), k_)]),
                                                v_f64.as_pointer()))
            ours = builder.and_(builder.icmp_signed("==", new_face, faces), builder.icmp_signed("==", new_slot, slots))
            all_ours = builder.icmp_unsigned("==", builder.bitcast(ours, ir.IntType(lanes)),
                                             ir.Constant(ir.IntType(lanes), (1 << lanes) - 1))
            with builder.if_else(all_ours, likely=True) as (plain, blended):
                with plain:
                    for value, pointer in zip(weights, pointers):
                        builder.store(value, pointer, align=8)
                with blended:
                    for value, pointer in zip(weights, pointers):
                        builder.store(builder.select(win, value, _load_kept(builder, pointer, 8)), pointer, align=8)
        return context.get_dummy_value()
    return sig, codegen


def _masked_store(builder, value, pointer, mask, align):
    """Store the lanes of vector `value` at pointer where mask (a vector of i1) is set
    (LLVM's llvm.masked.store; one instruction with AVX-512)."""
    vector_type = value.type
    element = {ir.DoubleType(): "f64", ir.FloatType(): "f32", ir.IntType(32): "i32"}[vector_type.element]
    store = cgutils.get_or_insert_function(
        builder.module, ir.FunctionType(ir.VoidType(), [vector_type, pointer.type, ir.IntType(32), mask.type]),
        f"llvm.masked.store.v{vector_type.count}{element}.p0")
    builder.call(store, [value, pointer, ir.IntType(32)(align), mask])


def _store_winners(context, builder, signature, args, k, dz, faces, slot, win, want_bary, weights):
    """The stores of a masked step (_box_rows, _span_step8; LLVM IR): where mask `win` (a
    vector of i1) is set, depth dz (float32 vector), the face ids `faces` (int32 vector) and
    the slot (an int32) into band buffer entries k + j of the intrinsic's array arguments 0-2
    (best_depth, best_face, best_slot) and, when want_bary, the three weight vectors that
    weights() makes (float64) into the planes of argument 3 (best_q (3, P)).  Lanes where win
    is not set are left as they are."""
    lanes = faces.type.count
    f32, f64, i32, i64 = ir.FloatType(), ir.DoubleType(), ir.IntType(32), ir.IntType(64)
    _masked_store(builder, dz, _lane_pointer(context, builder, signature, args, 0, f32, k, lanes), win, 4)
    _masked_store(builder, faces, _lane_pointer(context, builder, signature, args, 1, i32, k, lanes), win, 4)
    _masked_store(builder, _broadcast(builder, slot, ir.VectorType(i32, lanes)),
                  _lane_pointer(context, builder, signature, args, 2, i32, k, lanes), win, 4)
    with builder.if_then(builder.icmp_unsigned("!=", want_bary, ir.Constant(want_bary.type, 0))):
        q = context.make_array(signature.args[3])(context, builder, args[3])
        plane = cgutils.unpack_tuple(builder, q.shape, 2)[1]
        for i, value in enumerate(weights()):
            pointer = builder.bitcast(builder.gep(q.data, [builder.add(builder.mul(plane, i64(i)), k)]),
                                      ir.VectorType(f64, lanes).as_pointer())
            _masked_store(builder, value, pointer, win, 8)


@intrinsic
def _span_step8(typingctx, best_depth, best_face, best_slot, best_q, k, n, z_first, zx, t0, face, slot, want_bary,
                m0, sx0, ws0, m1, sx1, ws1, m2, sx2, ws2, c0):
    """_span_step for MASKED_SPAN_LANES pixels, of which the first n (1 to 8) are the span's:
    the same operations lane by lane (depth z_first + zx (t0 + j), the depth test, weights
    q_i = (m_i + sx_i (c0 + j)) ws_i), and the winning lanes among the first n are stored
    with masked stores (_store_winners), which neither read the old weights nor touch the
    other lanes.  Every lane's depth and face are loaded: the band buffers need
    MASKED_SPAN_LANES entries of slack past their last pixel."""
    if not _step_buffers_typed(best_depth, best_face, best_slot, best_q):
        return None             # a typing error otherwise
    sig = types.void(best_depth, best_face, best_slot, best_q, types.intp, types.int64, types.float64, types.float64,
                     types.float64, types.int32, types.int32, types.boolean, *([types.float64] * 10))

    def codegen(context, builder, signature, args):
        (_, _, _, _, k_, n_, z_first_, zx_, t0_, face_, slot_, want_bary_,
         m0_, sx0_, ws0_, m1_, sx1_, ws1_, m2_, sx2_, ws2_, c0_) = args
        lanes = MASKED_SPAN_LANES
        f32, f64, i32, i64 = ir.FloatType(), ir.DoubleType(), ir.IntType(32), ir.IntType(64)
        v_f64, v_i32, v_i64 = (ir.VectorType(t, lanes) for t in (f64, i32, i64))

        def splat(x, vector_type=v_f64):
            return _broadcast(builder, x, vector_type)
        lane = ir.Constant(v_f64, [float(j) for j in range(lanes)])
        in_span = builder.icmp_signed("<", ir.Constant(v_i64, list(range(lanes))), splat(n_, v_i64))
        z = builder.fadd(splat(z_first_), builder.fmul(splat(zx_), builder.fadd(splat(t0_), lane)))
        old_depth = builder.load(_lane_pointer(context, builder, signature, args, 0, f32, k_, lanes), align=4)
        old_face = builder.load(_lane_pointer(context, builder, signature, args, 1, i32, k_, lanes), align=4)
        faces = splat(face_, v_i32)
        dz, wins = _depth_wins(builder, z, old_depth, faces, old_face)
        column = builder.fadd(splat(c0_), lane)
        _store_winners(context, builder, signature, args, k_, dz, faces, slot_, builder.and_(in_span, wins),
                       want_bary_, lambda: [builder.fmul(builder.fadd(splat(m), builder.fmul(splat(sx), column)),
                                                         splat(ws))
                                            for m, sx, ws in ((m0_, sx0_, ws0_), (m1_, sx1_, ws1_), (m2_, sx2_, ws2_))])
        return context.get_dummy_value()
    return sig, codegen


def _make_box_rows(lanes: int):
    """An intrinsic for scan_bands' vector rows: rows of a box at most `lanes`
    columns wide (bw), one after the other, each row's columns as lanes.  Row
    r (r < n_rows) is local row row0 + r of the triangle's box, band buffer
    entries k + r width + c (c < lanes; the buffers as _span_step's, with
    `lanes` entries of slack past the band's pixels: every lane is loaded).
    Column c of local row y is covered iff E_i = (e_i + sy_i y) + sx_i c >= 0
    for the three edges (e_i: the edge function minus its bias at the box's
    first pixel; exact integers), raster._spans' test; the edge vectors are
    made once and stepped by sy_i from row to row (exact, so the same
    values).  A row's covered columns (contiguous) make its span, whose first
    column f starts the depth: z = (z_row + zx f) + zx (c - f), raster.
    _fragments' operations (z_row: z0 + zy y).  Then _span_step's depth
    test, and where the triangle wins, depth, face, slot and (when
    want_bary) q_i = (E_i + bias_i) ws_i are stored (_store_winners: the
    other lanes are left as they are)."""
    @intrinsic
    def box_rows(typingctx, best_depth, best_face, best_slot, best_q, k, width, n_rows, bw, row0,
                 e0, sx0, sy0, bias0, ws0, e1, sx1, sy1, bias1, ws1, e2, sx2, sy2, bias2, ws2,
                 z0, zy, zx, face, slot, want_bary):
        if not _step_buffers_typed(best_depth, best_face, best_slot, best_q):
            return None             # a typing error otherwise
        sig = types.void(best_depth, best_face, best_slot, best_q, types.intp, types.intp, types.intp, types.int64,
                         *([types.float64] * 19), types.int32, types.int32, types.boolean)

        def codegen(context, builder, signature, args):
            (_, _, _, _, k_, width_, n_rows_, bw_, row0_, e0_, sx0_, sy0_, bias0_, ws0_, e1_, sx1_, sy1_, bias1_,
             ws1_, e2_, sx2_, sy2_, bias2_, ws2_, z0_, zy_, zx_, face_, slot_, want_bary_) = args
            f32, f64, i32, i64 = ir.FloatType(), ir.DoubleType(), ir.IntType(32), ir.IntType(64)
            v_f64, v_i32, v_i64 = (ir.VectorType(t, lanes) for t in (f64, i32, i64))

            def splat(x, vector_type=v_f64):
                return _broadcast(builder, x, vector_type)

            def constant(x):
                return ir.Constant(v_f64, [x] * lanes)
            column = ir.Constant(v_f64, [float(c) for c in range(lanes)])
            in_box = builder.icmp_signed("<", ir.Constant(v_i64, list(range(lanes))), splat(bw_, v_i64))
            edge_steps = ((e0_, sx0_, sy0_), (e1_, sx1_, sy1_), (e2_, sx2_, sy2_))
            # the first row's edge vectors, kept in slots that LLVM turns into registers
            edge_slots = []
            for e, sx, sy in edge_steps:
                cell = cgutils.alloca_once(builder, v_f64)
                n_first = builder.fadd(e, builder.fmul(sy, row0_))                    # exact integers
                builder.store(builder.fadd(splat(n_first), builder.fmul(splat(sx), column)), cell)
                edge_slots.append(cell)
            faces = splat(face_, v_i32)
            with cgutils.for_range(builder, n_rows_) as loop:
                r = loop.index
                row_f = builder.fadd(row0_, builder.sitofp(r, f64))
                k_row = builder.add(k_, builder.mul(r, width_))
                edges = [builder.load(s) for s in edge_slots]
                covered = in_box
                for e in edges:
                    covered = builder.and_(covered, builder.fcmp_ordered(">=", e, constant(0.0)))
                # the span's first column (rows where none is covered: then no lane is stored)
                bits = builder.zext(builder.bitcast(covered, ir.IntType(lanes)), i64)
                first = builder.sitofp(builder.cttz(bits, ir.Constant(ir.IntType(1), 0)), f64)
                z_row = builder.fadd(z0_, builder.fmul(zy_, row_f))
                z_first = builder.fadd(z_row, builder.fmul(zx_, first))
                z = builder.fadd(splat(z_first), builder.fmul(splat(zx_), builder.fsub(column, splat(first))))
                # element alignment only: a box starts anywhere
                old_depth = builder.load(_lane_pointer(context, builder, signature, args, 0, f32, k_row, lanes),
                                         align=4)
                old_face = builder.load(_lane_pointer(context, builder, signature, args, 1, i32, k_row, lanes),
                                        align=4)
                dz, wins = _depth_wins(builder, z, old_depth, faces, old_face)
                _store_winners(context, builder, signature, args, k_row, dz, faces, slot_,
                               builder.and_(covered, wins), want_bary_,
                               lambda: [builder.fmul(builder.fadd(e, splat(bias)), splat(ws))
                                        for e, bias, ws in zip(edges, (bias0_, bias1_, bias2_), (ws0_, ws1_, ws2_))])
                for e, (_, _, sy), s in zip(edges, edge_steps, edge_slots):
                    builder.store(builder.fadd(e, splat(sy)), s)
            return context.get_dummy_value()
        return sig, codegen
    return box_rows


_box_rows4 = _make_box_rows(4)             # boxes of 1 to 4 columns: most of a fine mesh's
_box_rows8 = _make_box_rows(8)
_box_rows16 = _make_box_rows(ROW_LANES)    # 9 to ROW_BOX columns


@numba.njit(inline="always")
def _floor(x):
    # math.floor (an int64) back to float64: exact for the values here (finite, below 2**53),
    # and cheaper to compile than the np.floor ufunc
    return float(math.floor(x))


@numba.njit(inline="always")
def _pixel_range(a, b, c, size):
    """The first and last pixel index (int64) along one axis whose centre
    three fixed-point window coordinates a, b, c can reach, clamped to
    [0, size - 1] (raster._setup's box); empty where last < first.  In
    integers: the same values (exact below 2**53), with no conversions back
    to float."""
    half = SUBPIXEL // 2
    first = max(math.ceil((min(min(a, b), c) - half) / SUBPIXEL), 0)
    last = min(math.floor((max(max(a, b), c) - half) / SUBPIXEL), size - 1)
    return first, last


@numba.njit(inline="always")
def _pixel_box(X0, X1, X2, Y0, Y1, Y2, width, height):
    """The first and last column and row (int64) of a triangle's pixel box
    (_pixel_range of its corners' X and Y)."""
    x0, x1 = _pixel_range(X0, X1, X2, width)
    y0, y1 = _pixel_range(Y0, Y1, Y2, height)
    return x0, x1, y0, y1


@numba.njit(inline="always")
def _edge(xa, ya, xb, yb, sign, ox, oy):
    """The edge a -> b (fixed-point window coordinates, sign: the triangle's
    orientation): its edge function at (ox, oy) minus the top-left bias, the
    bias, and its steps per pixel in x and y (raster._setup's operations)."""
    dx = (xb - xa) * sign
    dy = (yb - ya) * sign
    bias = 0.0 if (dy < 0 or (dy == 0 and dx > 0)) else 1.0
    return dy * (xa - ox) - dx * (ya - oy) - bias, bias, -dy * SUBPIXEL, dx * SUBPIXEL


@numba.njit(inline="always")
def _clip_to_edge(e, step, lo, hi):
    """[lo, hi] of whole steps t narrowed to those where the edge function
    e + step * t stays >= 0 (raster._span_bounds for rows, raster._spans for
    columns); unchanged where step is 0."""
    if step != 0:
        f = _floor(e / abs(step))
        if step > 0:
            lo = max(lo, -f)
        else:
            hi = min(hi, f)
    return lo, hi


@numba.njit(inline="always")
def _outcode(x, y, z, w):
    """A clip-space vertex's frustum and guard-band outcode (raster._frustum_codes).
    Written without branches (each bit from a comparison), so that the
    loop calling it vectorises."""
    limit = GUARD_BAND * w
    return ((x > w) * OUT_RIGHT | (x < -w) * OUT_LEFT | (y > w) * OUT_TOP | (y < -w) * OUT_BOTTOM
            | (z > w) * OUT_FAR | (z < -w) * OUT_NEAR | ((abs(x) > limit) | (abs(y) > limit)) * OUT_GUARD)


@_jit
def project_window(lo, hi, vertices, projection, width, height, codes, win):
    """Vertices lo..hi-1 of vertices (V, 3) float64 (eye space) to outcodes
    codes (V,) uint8 and window coordinates win (V, 4) float64, both arrays
    C-contiguous (fixed-point
    X, Y; 1 / w; NDC z), the same operations in the same order
    (raster._clip_space: projection (4, 4) times (x, y, z, 1) in
    transforms.apply_rows' order; raster._frustum_codes, _project).

    The loop runs over flat views that start at vertex lo, with the
    projection's entries in locals: its indices then cannot be negative,
    the rows' strides (3 and 4) are constants and no store can change the
    matrix, so the compiler vectorises it (about 3x faster than indexing
    the (V, k) arrays, whose row stride it cannot know)."""
    half_w = 0.5 * width
    half_h = 0.5 * height
    p = projection
    p00, p01, p02, p03 = p[0, 0], p[0, 1], p[0, 2], p[0, 3]
    p10, p11, p12, p13 = p[1, 0], p[1, 1], p[1, 2], p[1, 3]
    p20, p21, p22, p23 = p[2, 0], p[2, 1], p[2, 2], p[2, 3]
    p30, p31, p32, p33 = p[3, 0], p[3, 1], p[3, 2], p[3, 3]
    eye = vertices.reshape(vertices.size)[3 * lo:3 * hi]
    out_code = codes[lo:hi]
    out_win = win.reshape(win.size)[4 * lo:4 * hi]
    for v in range(hi - lo):
        ex = eye[3 * v]
        ey = eye[3 * v + 1]
        ez = eye[3 * v + 2]
        x = ((ex * p00 + ey * p01) + ez * p02) + p03
        y = ((ex * p10 + ey * p11) + ez * p12) + p13
        z = ((ex * p20 + ey * p21) + ez * p22) + p23
        w = ((ex * p30 + ey * p31) + ez * p32) + p33
        out_code[v] = _outcode(x, y, z, w)
        inv_w = 1.0 / w
        out_win[4 * v] = np.rint((x * inv_w + 1.0) * half_w * SUBPIXEL)
        out_win[4 * v + 1] = np.rint((1.0 - y * inv_w) * half_h * SUBPIXEL)
        out_win[4 * v + 2] = inv_w
        out_win[4 * v + 3] = z * inv_w


@_jit
def clip_space(lo, hi, vertices, projection, clip):
    """Clip-space positions clip (V, 4) float64 of vertices lo..hi-1 of
    vertices (V, 3) float64, as project_window computes them."""
    for v in range(lo, hi):
        ex = vertices[v, 0]
        ey = vertices[v, 1]
        ez = vertices[v, 2]
        for r in range(4):
            clip[v, r] = ((ex * projection[r, 0] + ey * projection[r, 1]) + ez * projection[r, 2]) + projection[r, 3]


@numba.njit(inline="always")
def _setup_in_band(X0, Y0, d0, X1, Y1, d1, X2, Y2, d2, width, height, gy0, gy1):
    """One triangle's setup for the band of image rows gy0..gy1 (raster._setup,
    _span_bounds and the depth plane, in their order of operations: every
    fixed-point quantity is an integer below 2**53, exact), from its corners'
    fixed-point window coordinates X, Y and NDC depths d.  Returns (area,
    x0, y0, bw, row_a, row_b, e0, bias0, sx0, sy0, e1, ..., sy2, z0, zx,
    zy): |A|; the pixel box's first column and row and its width; the local
    rows row_a..row_b to scan (row_a > row_b: none in this band, the
    triangle empty or off the image); edge i (from corner (i + 1) % 3 to
    (i + 2) % 3, top-left rule) at the box's first pixel centre minus its
    bias, the bias, its steps per pixel; the depth plane there and its steps."""
    half = SUBPIXEL // 2
    area = (X1 - X0) * (Y2 - Y0) - (Y1 - Y0) * (X2 - X0)
    sign = 1.0 if area > 0 else -1.0
    x0, x1, y0, y1 = _pixel_box(X0, X1, X2, Y0, Y1, Y2, width, height)
    if area == 0 or x1 < x0 or y1 < y0:
        z = 0.0
        return z, 0, 0, 0, 0, -1, z, z, z, z, z, z, z, z, z, z, z, z, z, z, z
    ox = float(x0) * SUBPIXEL + half
    oy = float(y0) * SUBPIXEL + half
    e0, bias0, sx0, sy0 = _edge(X1, Y1, X2, Y2, sign, ox, oy)
    e1, bias1, sx1, sy1 = _edge(X2, Y2, X0, Y0, sign, ox, oy)
    e2, bias2, sx2, sy2 = _edge(X0, Y0, X1, Y1, sign, ox, oy)
    # horizontal edges bound whole rows
    first_row = 0.0
    last_row = float(y1 - y0)
    if sx0 == 0:
        first_row, last_row = _clip_to_edge(e0, sy0, first_row, last_row)
    if sx1 == 0:
        first_row, last_row = _clip_to_edge(e1, sy1, first_row, last_row)
    if sx2 == 0:
        first_row, last_row = _clip_to_edge(e2, sy2, first_row, last_row)
    row_a = max(int(first_row), gy0 - y0)
    row_b = min(int(last_row), gy1 - y0)
    area = abs(area)
    inv_area = 1.0 / area
    # depth plane z = sum_i E_i z_i / A
    z0 = ((e0 + bias0) * d0 + (e1 + bias1) * d1 + (e2 + bias2) * d2) * inv_area
    zx = (sx0 * d0 + sx1 * d1 + sx2 * d2) * inv_area
    zy = (sy0 * d0 + sy1 * d1 + sy2 * d2) * inv_area
    return (area, x0, y0, x1 - x0 + 1, row_a, row_b, e0, bias0, sx0, sy0, e1, bias1, sx1, sy1,
            e2, bias2, sx2, sy2, z0, zx, zy)


@numba.njit(inline="always")
def _band_range(X0, X1, X2, Y0, Y1, Y2, height, band_shift):
    """The first and last band that a triangle's pixel box reaches (its rows,
    _pixel_range, and the emptiness of a zero area); last < first for
    none.  A triangle's rows that can hold pixels lie in its box, so binning
    by the box loses none (the scan finds the exact rows).  The box's
    columns are left to the scan's setup, which drops a triangle between two
    columns of pixel centres: at 1920x1080 a 518k-triangle sphere's binning
    took 0.35 ms less (one thread) for 0.9% more triangles binned."""
    area = (X1 - X0) * (Y2 - Y0) - (Y1 - Y0) * (X2 - X0)
    y0, y1 = _pixel_range(Y0, Y1, Y2, height)
    if area == 0 or y1 < y0:
        return 0, -1
    return y0 >> band_shift, y1 >> band_shift


@_jit
def bin_faces(lo, hi, faces, codes, hidden, skip_hidden, win, height, band_shift, kept_face, kept_bands,
              band_counts, clipped):
    """Faces lo..hi-1 of faces (F, 3) int32, by their vertices' outcodes
    codes (V,) uint8 (raster._classify) and window coordinates win (V, 4):
    those to scan as they are go, ascending, to kept_face[lo:lo + k] (F,)
    int32, with the first and last band their box reaches in
    kept_bands[lo:lo + k] (F,) int64 (first | last << 32), and count in
    band_counts (B,) int64.  Hidden faces (hidden[f] (F,) bool, when
    skip_hidden), those outside the view volume and empty ones are left
    out; those to clip first go to clipped[lo:lo + n] (F,) int32,
    ascending.  Returns (k, n).  Only the faces kept are written: most of a
    closed mesh's are hidden, and a fill pass then reads the kept ones
    alone (fill_band_items)."""
    n_kept = 0
    n_clipped = 0
    band = -1
    count = 0
    for f in range(lo, hi):
        # unsigned indices: numba adds no negative-index wrap-around to each load
        u = np.uint64(f)
        if skip_hidden and hidden[u]:
            continue
        v0 = np.uint64(faces[u, 0])
        v1 = np.uint64(faces[u, 1])
        v2 = np.uint64(faces[u, 2])
        c0 = codes[v0]
        c1 = codes[v1]
        c2 = codes[v2]
        if (c0 & c1 & c2 & OUT_VOLUME) != 0:
            continue
        if ((c0 | c1 | c2) & (OUT_NEAR | OUT_GUARD)) != 0:
            clipped[lo + n_clipped] = f
            n_clipped += 1
            continue
        b0, b1 = _band_range(win[v0, 0], win[v1, 0], win[v2, 0], win[v0, 1], win[v1, 1], win[v2, 1],
                             height, band_shift)
        if b1 < b0:
            continue
        at = np.uint64(lo + n_kept)
        kept_face[at] = f
        kept_bands[at] = b0 | (b1 << 32)
        n_kept += 1
        for b in range(b0, b1 + 1):
            if b != band:           # as in fill_band_items: the current band's count in a register
                if band >= 0:
                    band_counts[np.uint64(band)] = count
                band = b
                count = band_counts[np.uint64(b)]
            count += 1
    if band >= 0:
        band_counts[np.uint64(band)] = count
    return n_kept, n_clipped


@_jit
def bin_pieces(piece_x, piece_y, height, band_shift, first_id, kept_id, kept_bands, band_counts):
    """bin_faces for the clipped pieces: corners piece_x, piece_y (Q, 3)
    float64 window coordinates.  The pieces that reach a band go, as
    triangles first_id + p, to kept_id (Q,) int32 with their bands in
    kept_bands (Q,) int64, and count in band_counts (B,) int64; returns how
    many."""
    n_kept = 0
    for p in range(piece_x.shape[0]):
        b0, b1 = _band_range(piece_x[p, 0], piece_x[p, 1], piece_x[p, 2], piece_y[p, 0], piece_y[p, 1],
                             piece_y[p, 2], height, band_shift)
        if b1 < b0:
            continue
        kept_id[n_kept] = first_id + p
        kept_bands[n_kept] = b0 | (b1 << 32)
        n_kept += 1
        for b in range(b0, b1 + 1):
            band_counts[b] += 1
    return n_kept


@_jit
def fill_band_items(lo, n, kept_id, kept_bands, band_start, items):
    """Write the triangles bin_faces or bin_pieces kept, entries lo..lo+n-1
    of kept_id and kept_bands, into the bands they reach: band b's next slot
    is items[band_start[b]] (band_start (B,) int64, advanced here)."""
    # the current band's next slot kept in a register while consecutive triangles (neighbours
    # in the mesh, mostly) fall in the same band: no store-to-load chain through band_start
    # (unsigned indices: numba adds no negative-index wrap-around to each access)
    band = -1
    slot = np.uint64(0)
    for i in range(lo, lo + n):
        r = kept_bands[np.uint64(i)]
        triangle = kept_id[np.uint64(i)]
        for b in range(r & 0xFFFFFFFF, (r >> 32) + 1):
            if b != band:
                if band >= 0:
                    band_start[np.uint64(band)] = slot
                band = b
                slot = np.uint64(band_start[np.uint64(b)])
            items[slot] = triangle
            slot += np.uint64(1)
    if band >= 0:
        band_start[np.uint64(band)] = slot


# _setup_lanes' fields, each a run of SETUP_LANES float64 lanes: the corners' (X, Y, 1 / w, z) (12
# fields), then _setup_in_band's results and the weights' scales
(_L_AREA, _L_X0, _L_Y0, _L_BW, _L_ROW_A, _L_ROW_B, _L_E0, _L_BIAS0, _L_SX0, _L_SY0, _L_E1, _L_BIAS1, _L_SX1, _L_SY1,
 _L_E2, _L_BIAS2, _L_SX2, _L_SY2, _L_Z0, _L_ZX, _L_ZY, _L_WS0, _L_WS1, _L_WS2) = range(12, 36)
_LANE_FIELDS = 36


@numba.njit(inline="always")
def _gather_lanes(lanes, items, j, last_item, n_faces, faces, win, piece_x, piece_y, piece_inv_w, piece_z):
    """The corners of triangles items[j], items[j + 1], ... (the last, items[last_item],
    repeated past it) into _setup_lanes' first 12 fields, SETUP_LANES of them: a face's
    from win[faces[t]], a clipped piece's from piece_x, piece_y, piece_inv_w, piece_z
    (scan_bands' argument conventions).  Returns whether any was a piece."""
    pieces = False
    n = SETUP_LANES
    for i in range(n):
        t = items[np.uint64(min(j + i, last_item))]
        if t < n_faces:
            for c in range(3):
                # unsigned: no negative-index wrap-around on these loads
                v = np.uint64(faces[np.uint64(t), c])
                lanes[(4 * c) * n + i] = win[v, 0]
                lanes[(4 * c + 1) * n + i] = win[v, 1]
                lanes[(4 * c + 2) * n + i] = win[v, 2]
                lanes[(4 * c + 3) * n + i] = win[v, 3]
        else:
            pieces = True
            p = t - n_faces
            for c in range(3):
                lanes[(4 * c) * n + i] = piece_x[p, c]
                lanes[(4 * c + 1) * n + i] = piece_y[p, c]
                lanes[(4 * c + 2) * n + i] = piece_inv_w[p, c]
                lanes[(4 * c + 3) * n + i] = piece_z[p, c]
    return pieces


@numba.njit(inline="always")
def _setup_lanes(lanes, width, height, gy0, gy1):
    """_setup_in_band for SETUP_LANES triangles at once, for the band of image
    rows gy0..gy1: lanes (_LANE_FIELDS * SETUP_LANES,) float64 holds each
    field as SETUP_LANES lanes (field f of lane i at f * SETUP_LANES + i);
    fields 0-11 are the corners' X, Y, 1 / w and z (corner 0, 1, 2), read
    here, and the _L_* fields are written: _setup_in_band's results
    (integers as float64, exact) and the weights' scales ws_i = (1 / w_i) / A.
    One loop of a constant length over one array at constant offsets, with
    no call and no store that could alias a load: LLVM vectorises it
    (_setup_in_band's branches become selects), eight triangles a step with
    AVX-512, with the scalar code's operations lane by lane, so the same
    values (a triangle's setup took 22 ns one at a time, 5 ns this way, at
    1920x1080 on the 518k-triangle sphere)."""
    n = SETUP_LANES
    for i in range(n):
        (area, x0, y0, bw, row_a, row_b, e0, bias0, sx0, sy0, e1, bias1, sx1, sy1, e2, bias2, sx2, sy2,
         z0, zx, zy) = _setup_in_band(lanes[i], lanes[n + i], lanes[3 * n + i], lanes[4 * n + i],
                                      lanes[5 * n + i], lanes[7 * n + i], lanes[8 * n + i], lanes[9 * n + i],
                                      lanes[11 * n + i], width, height, gy0, gy1)
        lanes[_L_AREA * n + i] = area
        lanes[_L_X0 * n + i] = x0
        lanes[_L_Y0 * n + i] = y0
        lanes[_L_BW * n + i] = bw
        lanes[_L_ROW_A * n + i] = row_a
        lanes[_L_ROW_B * n + i] = row_b
        lanes[_L_E0 * n + i] = e0
        lanes[_L_BIAS0 * n + i] = bias0
        lanes[_L_SX0 * n + i] = sx0
        lanes[_L_SY0 * n + i] = sy0
        lanes[_L_E1 * n + i] = e1
        lanes[_L_BIAS1 * n + i] = bias1
        lanes[_L_SX1 * n + i] = sx1
        lanes[_L_SY1 * n + i] = sy1
        lanes[_L_E2 * n + i] = e2
        lanes[_L_BIAS2 * n + i] = bias2
        lanes[_L_SX2 * n + i] = sx2
        lanes[_L_SY2 * n + i] = sy2
        lanes[_L_Z0 * n + i] = z0
        lanes[_L_ZX * n + i] = zx
        lanes[_L_ZY * n + i] = zy
        # raster._barycentric_weights: q_i = E_i * (w_i / A) at each fragment, E_i its edge
        # function there (exact: the sum of the same integers as raster's)
        lanes[_L_WS0 * n + i] = lanes[2 * n + i] / area
        lanes[_L_WS1 * n + i] = lanes[6 * n + i] / area
        lanes[_L_WS2 * n + i] = lanes[10 * n + i] / area


@numba.njit(inline="always")
def _lane_setup(lanes, i):
    """Lane i's setup from _setup_lanes: (x0, y0, bw, e0, bias0, sx0, sy0,
    ..., sy2, z0, zx, zy, ws0, ws1, ws2), the integers as int64."""
    n = SETUP_LANES
    return (int(lanes[_L_X0 * n + i]), int(lanes[_L_Y0 * n + i]), int(lanes[_L_BW * n + i]),
            lanes[_L_E0 * n + i], lanes[_L_BIAS0 * n + i], lanes[_L_SX0 * n + i], lanes[_L_SY0 * n + i],
            lanes[_L_E1 * n + i], lanes[_L_BIAS1 * n + i], lanes[_L_SX1 * n + i], lanes[_L_SY1 * n + i],
            lanes[_L_E2 * n + i], lanes[_L_BIAS2 * n + i], lanes[_L_SX2 * n + i], lanes[_L_SY2 * n + i],
            lanes[_L_Z0 * n + i], lanes[_L_ZX * n + i], lanes[_L_ZY * n + i],
            lanes[_L_WS0 * n + i], lanes[_L_WS1 * n + i], lanes[_L_WS2 * n + i])


@_jit
def scan_bands(next_band, band_shift, small_box, vector_rows, row_box, offsets, items, n_faces, faces, win,
               piece_x, piece_y, piece_inv_w, piece_z, piece_face, piece_bary, face_material, width, height,
               face_id, want_material, material_id, want_depth, depth, want_bary, bary, best_depth, best_face,
               best_slot, best_q):
    """Rasterize bands into the G-buffer arrays, taking them one at a time
    from the counter next_band (1,) int64 shared with the other threads
    running this function (_fetch_add: each band goes to one thread; the band
    order is ascending, so the last ones taken, the image's bottom rows,
    are often empty and quick), until none is left:
    face_id (H, W) int32, when want_material material_id (H, W) int32,
    when want_depth depth (H, W) float32 and, when want_bary, the
    barycentric planes bary (3, H, W) (float32 or float64).  Every pixel of
    the bands is written (empty: -1, -1, 1), the barycentric planes where
    covered and between the covered pixels of a row (zeros there) only.

    Band b's triangles are items[offsets[b]:offsets[b + 1]] (fill_band_items):
    t < n_faces is face t, its corners' window coordinates win[faces[t]]
    (win (V, 4) float64, faces (F, 3) int32); t >= n_faces is clipped piece
    p = t - n_faces (piece_* (Q, 3) float64, piece_face (Q,) int32), whose
    corners have the original face's barycentrics piece_bary[p] (3, 3).
    Each triangle is set up here (raster._setup's operations, in its
    order) in every band it reaches, SETUP_LANES of the band's triangles at
    a time (_setup_lanes, vectorised), then scanned on the band's rows.
    Without vector_rows, triangles at most small_box pixels wide test each
    pixel of their box, wider ones step their spans (_span_step, four
    pixels at a time, then the scalar loop).  With vector_rows, those at
    most min(row_box, ROW_LANES) wide take a row of their box at a time
    (_box_rows4, 8 and 16: all its rows in one call), wider ones step their spans eight pixels at a
    time (_span_step8, the last step masked); both need ROW_LANES entries
    of slack at the end of each band buffer.
    Bands no triangle reaches are filled with the empty values at once.
    Scratch, per band, with P = 2**band_shift * W entries: best_depth
    (float32), best_face, best_slot (int32) and best_q (3, P) float64: the
    nearest fragment's depth, face, band slot of its triangle and
    perspective weights q_i = E_i / (w_i A).  A slot is the triangle's place
    in the band's list: slot s holds triangle items[offsets[b] + s]."""
    n_bands = offsets.shape[0] - 1
    band_rows = 1 << band_shift
    # the narrow path's covered pixels of one triangle (at most band_rows rows of small_box
    # columns): local row << 8 | column
    cand_at = np.empty(band_rows * small_box, np.int64)
    # the setups of SETUP_LANES triangles at a time (_setup_lanes)
    lanes = np.empty(_LANE_FIELDS * SETUP_LANES)
    last_listed = offsets[n_bands] - 1
    while True:
        band = _fetch_add(next_band, 0, 1)
        if band >= n_bands:
            break
        gy0 = band << band_shift
        gy1 = min(gy0 + band_rows, height) - 1
        n_pix = (gy1 - gy0 + 1) * width
        first_item = offsets[band]
        if first_item == offsets[band + 1]:
            _write_empty_band(gy0, gy1, face_id, want_material, material_id, want_depth, depth)
            continue
        for k in range(n_pix):
            best_depth[k] = np.inf
            best_face[k] = -1
        pieces = False
        last_item = offsets[band + 1] - 1
        for j in range(first_item, last_item + 1):
            lane = (j - first_item) & (SETUP_LANES - 1)
            if lane == 0:
                # the next SETUP_LANES triangles' corners, then their setups at once
                pieces |= _gather_lanes(lanes, items, j, last_item, n_faces, faces, win, piece_x, piece_y,
                                        piece_inv_w, piece_z)
                _setup_lanes(lanes, width, height, gy0, gy1)
            # The corners of the next lanes' triangles lie scattered through faces and win: ask
            # for the face rows PREFETCH_FACES triangles past the next SETUP_LANES and for the
            # window coordinates of the corners SETUP_LANES ahead (whose face rows have arrived).
            ahead = items[np.uint64(min(j + SETUP_LANES + PREFETCH_FACES, last_listed))]
            if ahead < n_faces:
                _prefetch(faces, 3 * ahead)
            ahead = items[np.uint64(min(j + SETUP_LANES, last_listed))]
            if ahead < n_faces:
                ahead = np.uint64(ahead)
                _prefetch(win, 4 * faces[ahead, 0])
                _prefetch(win, 4 * faces[ahead, 1])
                _prefetch(win, 4 * faces[ahead, 2])
            row_a = int(lanes[_L_ROW_A * SETUP_LANES + lane])
            row_b = int(lanes[_L_ROW_B * SETUP_LANES + lane])
            if row_a > row_b:
                continue
            t = items[np.uint64(j)]
            face = t if t < n_faces else piece_face[t - n_faces]
            slot = j - first_item
            (x0, y0, bw, e0, bias0, sx0, sy0, e1, bias1, sx1, sy1, e2, bias2, sx2, sy2, z0, zx, zy, ws0, ws1,
             ws2) = _lane_setup(lanes, lane)
            if vector_rows and bw <= row_box and bw <= ROW_LANES:
                # a row at a time, its columns as lanes: no branch per pixel, and one store per
                # plane and row (the width's test is the same for every row of the triangle)
                k_row = (y0 + row_a - gy0) * width + x0
                n_rows = row_b - row_a + 1
                if bw <= 4:
                    _box_rows4(best_depth, best_face, best_slot, best_q, np.intp(k_row), np.intp(width),
                               np.intp(n_rows), np.int64(bw), float(row_a), e0, sx0, sy0, bias0, ws0,
                               e1, sx1, sy1, bias1, ws1, e2, sx2, sy2, bias2, ws2, z0, zy, zx,
                               np.int32(face), np.int32(slot), want_bary)
                elif bw <= 8:
                    _box_rows8(best_depth, best_face, best_slot, best_q, np.intp(k_row), np.intp(width),
                               np.intp(n_rows), np.int64(bw), float(row_a), e0, sx0, sy0, bias0, ws0,
                               e1, sx1, sy1, bias1, ws1, e2, sx2, sy2, bias2, ws2, z0, zy, zx,
                               np.int32(face), np.int32(slot), want_bary)
                else:
                    _box_rows16(best_depth, best_face, best_slot, best_q, np.intp(k_row), np.intp(width),
                                np.intp(n_rows), np.int64(bw), float(row_a), e0, sx0, sy0, bias0, ws0,
                                e1, sx1, sy1, bias1, ws1, e2, sx2, sy2, bias2, ws2, z0, zy, zx,
                                np.int32(face), np.int32(slot), want_bary)
                continue
            if bw <= small_box and not vector_rows:
                # Narrow boxes, in two passes.  First every pixel of the box is tested without
                # branches (covered iff E_i >= 0 for all i: integers below 2**53, stepped along
                # the row by adding sx_i, exact), and the covered ones are appended to a short
                # list (each store is made, the count advances only when covered).  Then only
                # the covered pixels take the depth test; a row's covered columns are
                # contiguous, the span raster._spans makes, whose depth starts at its first
                # pixel, the row's first in the list.  Whether a pixel is covered is
                # unpredictable: as a branch per pixel it cost a mispredicted jump or two a row.
                n_cand = 0
                row = row_a
                row_f = float(row_a)
                m0 = e0 + sy0 * row_f
                m1 = e1 + sy1 * row_f
                m2 = e2 + sy2 * row_f
                # One loop over the box's pixels, row after row, not a loop per row: a short
                # inner loop's exit is mispredicted on every row.  At a row's end the edge
                # functions jump back to the next row's first column (exact integers).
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
                    # the candidates come row by row, so a row's first is its first covered
                    # column (found here, not per box pixel in the pass above)
                    first = c if row != row_seen else first
                    row_seen = row
                    row_f = float(row)
                    zc = ((z0 + zy * row_f) + zx * float(first)) + zx * float(c - first)
                    if zc >= -1.0 and zc <= 1.0:
                        dz = np.float32((zc + 1.0) * 0.5)
                        # unsigned: numba then adds no negative-index wrap-around to each access
                        k = np.uint64((y0 + row - gy0) * width + x0 + c)
                        if dz < best_depth[k] or (dz == best_depth[k] and face < best_face[k]):
                            best_depth[k] = dz
                            best_face[k] = face
                            best_slot[k] = slot
                            if want_bary:
                                c_f = float(c)
                                best_q[0, k] = (((e0 + sy0 * row_f) + bias0) + sx0 * c_f) * ws0
                                best_q[1, k] = (((e1 + sy1 * row_f) + bias1) + sx1 * c_f) * ws1
                                best_q[2, k] = (((e2 + sy2 * row_f) + bias2) + sx2 * c_f) * ws2
                continue
            last_col = bw - 1.0
            for row in range(row_a, row_b + 1):
                # raster._spans: the covered local columns of this row, exactly
                row_f = float(row)
                n0 = e0 + sy0 * row_f
                n1 = e1 + sy1 * row_f
                n2 = e2 + sy2 * row_f
                lo = 0.0
                hi = last_col
                if sx0 != 0:
                    lo, hi = _clip_to_edge(n0, sx0, lo, hi)
                if sx1 != 0:
                    lo, hi = _clip_to_edge(n1, sx1, lo, hi)
                if sx2 != 0:
                    lo, hi = _clip_to_edge(n2, sx2, lo, hi)
                if lo > hi:
                    continue
                # raster._fragments: depth at the span's first pixel, then along it
                z_first = (z0 + zy * row_f) + zx * lo
                first = int(lo)
                base = (y0 + row - gy0) * width + x0
                # the edge functions plus their bias, so that E_i = m_i + sx_i c (exact)
                m0 = n0 + bias0
                m1 = n1 + bias1
                m2 = n2 + bias2
                last = int(hi)
                if vector_rows:
                    # MASKED_SPAN_LANES pixels at a time, the last step masked at the span's end
                    c = first
                    while c <= last:
                        _span_step8(best_depth, best_face, best_slot, best_q, np.intp(base + c),
                                    np.int64(last - c + 1), z_first, zx, float(c - first), np.int32(face),
                                    np.int32(slot), want_bary, m0, sx0, ws0, m1, sx1, ws1, m2, sx2, ws2, float(c))
                        c += MASKED_SPAN_LANES
                    continue
                if last - first + 1 >= _SPAN_LANES:
                    # spans of _SPAN_LANES pixels or more, _SPAN_LANES at a time; the last step
                    # ends at the span's last pixel, overlapping the one before (its pixels there
                    # were won, or not, already, and keep their values)
                    c = first
                    while True:
                        _span_step(best_depth, best_face, best_slot, best_q, np.intp(base + c), z_first, zx,
                                   float(c - first), np.int32(face), np.int32(slot), want_bary,
                                   m0, sx0, ws0, m1, sx1, ws1, m2, sx2, ws2, float(c))
                        if c == last - (_SPAN_LANES - 1):
                            break
                        c = min(c + _SPAN_LANES, last - (_SPAN_LANES - 1))
                    continue
                for c in range(first, last + 1):
                    zc = z_first + zx * float(c - first)
                    if zc >= -1.0 and zc <= 1.0:
                        dz = np.float32((zc + 1.0) * 0.5)
                        k = np.uint64(base + c)
                        # the smallest (depth, face id) wins: raster's depth key.  (Written out in
                        # both paths: a helper given the arrays would cost numba's reference
                        # counting of each array on every call, several times this test.)
                        if dz < best_depth[k] or (dz == best_depth[k] and face < best_face[k]):
                            best_depth[k] = dz
                            best_face[k] = face
                            best_slot[k] = slot
                            if want_bary:
                                c_f = float(c)
                                best_q[0, k] = (m0 + sx0 * c_f) * ws0
                                best_q[1, k] = (m1 + sx1 * c_f) * ws1
                                best_q[2, k] = (m2 + sx2 * c_f) * ws2
        _write_band(gy0, gy1, width, n_faces, face_material, face_id, want_material, material_id, want_depth, depth,
                    want_bary, bary, pieces, best_depth, best_face, best_slot, best_q, items[first_item:], piece_bary)


@numba.njit(inline="always")
def _write_empty_band(gy0, gy1, face_id, want_material, material_id, want_depth, depth):
    """Image rows gy0..gy1 of the G-buffer as no triangle covers them (the
    barycentric planes are left as they are: GBuffer.bary_planes zeroes them
    where empty on first use)."""
    for y in range(gy0, gy1 + 1):
        face_id[y, :] = -1
        if want_material:
            material_id[y, :] = -1
        if want_depth:
            depth[y, :] = 1.0


@numba.njit(inline="always")
def _write_band(gy0, gy1, width, n_faces, face_material, face_id, want_material, material_id, want_depth, depth,
                want_bary, bary, pieces, best_depth, best_face, best_slot, best_q, band_items, piece_bary):
    """Write a band's nearest fragments (scan_bands' scratch) into image rows
    gy0..gy1 of the G-buffer.  Each plane is written by a loop of its own,
    without branches, over views that start at the loop's first pixel: with
    indices that cannot be negative, the compiler vectorises these loops
    with plain vector loads and stores (numba's negative-index wrap-around
    otherwise makes them gathers and scatters).  band_items: the band's
    triangles by slot (scan_bands' items from the band's first)."""
    for y in range(gy0, gy1 + 1):
        k0 = (y - gy0) * width
        row_face = best_face[k0:k0 + width]
        row_depth = best_depth[k0:k0 + width]
        out_face = face_id[y]
        # the row's first and last covered pixel: the barycentrics are divided out between them
        x_first = width
        x_last = -1
        for x in range(width):
            face = row_face[x]
            out_face[x] = face                                      # -1 where empty
            covered = face >= 0
            x_first = min(x_first, x if covered else width)
            x_last = max(x_last, x if covered else -1)
        if want_depth:
            out_depth = depth[y]
            for x in range(width):
                out_depth[x] = min(row_depth[x], np.float32(1.0))   # inf where empty
        if want_material:
            out_material = material_id[y]
            for x in range(width):
                face = row_face[x]
                out_material[x] = face_material[face] if face >= 0 else -1
        # the barycentric planes between the row's first and last covered pixel only: the
        # pixels outside are empty, and GBuffer.bary_planes zeroes them on first use
        if not want_bary or x_first > x_last:
            continue
        # raster._write_winners: perspective-correct barycentrics b_i = q_i / sum(q)
        # (empty pixels: 0 / 1), stored rounded to the planes' dtype
        n = x_last + 1 - x_first
        k1 = k0 + x_first
        span_face = best_face[k1:k1 + n]
        span_q0 = best_q[0, k1:k1 + n]
        span_q1 = best_q[1, k1:k1 + n]
        span_q2 = best_q[2, k1:k1 + n]
        out0 = bary[0, y, x_first:x_first + n]
        out1 = bary[1, y, x_first:x_first + n]
        out2 = bary[2, y, x_first:x_first + n]
        for x in range(n):
            covered = span_face[x] >= 0
            q0 = span_q0[x] if covered else 0.0
            q1 = span_q1[x] if covered else 0.0
            q2 = span_q2[x] if covered else 0.0
            total = (q0 + q1) + q2 if covered else 1.0
            out0[x] = q0 / total
            out1[x] = q1 / total
            out2[x] = q2 / total
        if not pieces:
            continue
        # clipped pieces' barycentrics, mapped to the original face
        for x in range(x_first, x_last + 1):
            if best_face[k0 + x] < 0:
                continue
            t = band_items[best_slot[k0 + x]]
            if t < n_faces:
                continue
            q0 = best_q[0, k0 + x]
            q1 = best_q[1, k0 + x]
            q2 = best_q[2, k0 + x]
            total = (q0 + q1) + q2
            b0 = q0 / total
            b1 = q1 / total
            b2 = q2 / total
            # np.einsum("ni,nij->nj"): a sum from zero, corner by corner
            p = t - n_faces
            bary[0, y, x] = ((0.0 + b0 * piece_bary[p, 0, 0]) + b1 * piece_bary[p, 1, 0]) + b2 * piece_bary[p, 2, 0]
            bary[1, y, x] = ((0.0 + b0 * piece_bary[p, 0, 1]) + b1 * piece_bary[p, 1, 1]) + b2 * piece_bary[p, 2, 1]
            bary[2, y, x] = ((0.0 + b0 * piece_bary[p, 0, 2]) + b1 * piece_bary[p, 1, 2]) + b2 * piece_bary[p, 2, 2]


# band_lists' shared counters: indices into its sync (SYNC_SIZE,) int64 array, each on a
# 64-byte line of its own, so that one counter's traffic does not slow the others'
_PROJECT_NEXT, _PROJECT_DONE, _BIN_NEXT, _BIN_DONE, _LISTS, _FILL_NEXT, _FILL_DONE, _BAND_NEXT = range(0, 64, 8)
SYNC_SIZE = 64
# sync[_LISTS]: the band lists' state once the faces are binned
LISTS_READY = 1         # filled by band_lists, then scanned
LISTS_CLIP = 2          # some faces are to be clipped first: the caller clips them and goes on
LISTS_GROW = 3          # the lists need more entries than items holds: the caller makes room and goes on
PASS_CHUNK = 8192       # vertices or faces a thread takes at a time in band_lists


@numba.njit(inline="always")
def _wait_for(sync, index, value):
    """Spin until sync[index] reaches value (the threads it waits for are all running)."""
    while _load_acquire(sync, index) < value:
        _spin_pause()


@_jit
def band_lists(go_on, sync, chunk, vertices, projection, width, height, codes, win, faces, hidden, skip_hidden,
               band_shift, kept_face, kept_bands, n_kept, counts, n_clipped, clipped, offsets, starts, items):
    """The passes before a scan (project_window, bin_faces, the band lists'
    offsets, fill_band_items), run by every thread that calls this with the
    same arguments, in one call each, with no return to Python between
    passes; returns whether the lists are ready, for the scan the thread
    goes on to (scan_bands, raster_depth.scan_depth_bands, taking bands from
    sync[_BAND_NEXT]).  The threads take the work of
    each pass in chunks of `chunk` vertices or faces (chunk c: c * chunk
    onwards) from the counters in sync (SYNC_SIZE,) int64 (zeros at first),
    then wait until every chunk is done.  Each pass's work is taken, not
    dealt out, so the lists depend neither on the number of threads nor on
    when each starts, and no thread waits for a thread that has not started
    (a task queued behind other work finds the passes done, or helps).
    chunk: PASS_CHUNK, or smaller in tests.

    Chunk c counts its triangles per band in counts[c] (C + 1, B) int64
    (zeros; the last row: the clipped pieces, filled by the caller), its
    faces kept in n_kept[c] and its faces to clip in n_clipped[c] (C,)
    int64 (kept_face, kept_bands and clipped from c * chunk on, as
    bin_faces writes them).  The thread that bins the last chunk writes
    offsets (B + 1,) and starts (C + 1, B) int64 (band b's slots for chunk
    c from starts[c, b]: faces ascending, then the pieces), then
    sync[_LISTS]: LISTS_READY, or LISTS_CLIP or LISTS_GROW (see there), on
    which every thread returns False without filling (BandLists.go_on
    goes on from there).  go_on: skip to the fill (the caller has clipped
    the faces, binned and filled the pieces and made offsets, starts and
    items, and sync's fill and band counters are still zeros).  The other
    arguments are the passes' (items (N,) int32: N at least the lists'
    length, offsets[B])."""
    n_vertices = vertices.shape[0]
    n_faces = faces.shape[0]
    n_chunks = counts.shape[0] - 1
    n_bands = counts.shape[1]
    if not go_on:
        n_vertex_chunks = max(1, (n_vertices + chunk - 1) // chunk)
        while True:
            c = _fetch_add(sync, _PROJECT_NEXT, 1)
            if c >= n_vertex_chunks:
                break
            project_window(c * chunk, min((c + 1) * chunk, n_vertices), vertices, projection, width,
                           height, codes, win)
            _fetch_add(sync, _PROJECT_DONE, 1)
        _wait_for(sync, _PROJECT_DONE, n_vertex_chunks)
        while True:
            c = _fetch_add(sync, _BIN_NEXT, 1)
            if c >= n_chunks:
                break
            n_kept[c], n_clipped[c] = bin_faces(c * chunk, min((c + 1) * chunk, n_faces), faces, codes, hidden,
                                                skip_hidden, win, height, band_shift, kept_face, kept_bands,
                                                counts[c], clipped)
            if _fetch_add(sync, _BIN_DONE, 1) == n_chunks - 1:
                # the last chunk binned: the lists' layout, by this thread alone (B (C + 1) sums)
                state = LISTS_READY
                for k in range(n_chunks):
                    if n_clipped[k] > 0:
                        state = LISTS_CLIP
                if state == LISTS_READY:
                    at = 0
                    for b in range(n_bands):
                        offsets[b] = at
                        for k in range(n_chunks + 1):
                            starts[k, b] = at
                            at += counts[k, b]
                    offsets[n_bands] = at
                    if at > items.shape[0]:
                        state = LISTS_GROW
                _store_release(sync, _LISTS, state)
        while _load_acquire(sync, _LISTS) == 0:
            _spin_pause()
        if _load_acquire(sync, _LISTS) != LISTS_READY:
            return False
    while True:
        c = _fetch_add(sync, _FILL_NEXT, 1)
        if c >= n_chunks:
            break
        fill_band_items(c * chunk, n_kept[c], kept_face, kept_bands, starts[c], items)
        _fetch_add(sync, _FILL_DONE, 1)
    _wait_for(sync, _FILL_DONE, n_chunks)
    return True


@_jit
def interpolate_rows(lo, hi, face_id, bary, faces, vertex_position, vertex_normal, position, normal):
    """Position and normal planes (3, H, W) of rows lo..hi-1 from face_id
    (H, W) int32, the barycentric planes bary (3, H, W) and the vertices'
    vertex_position, vertex_normal (V, 3) at faces (F, 3) int32, all in the
    planes' dtype: (b0 v0 + b1 v1) + b2 v2, each operation rounded
    (raster._interpolate_at); zero where face_id is -1."""
    for y in range(lo, hi):
        for x in range(face_id.shape[1]):
            face = face_id[y, x]
            if face < 0:
                for i in range(3):
                    position[i, y, x] = 0.0
                    normal[i, y, x] = 0.0
                continue
            w0 = bary[0, y, x]
            w1 = bary[1, y, x]
            w2 = bary[2, y, x]
            v0 = faces[face, 0]
            v1 = faces[face, 1]
            v2 = faces[face, 2]
            for i in range(3):
                position[i, y, x] = (vertex_position[v0, i] * w0 + vertex_position[v1, i] * w1) \
                    + vertex_position[v2, i] * w2
                normal[i, y, x] = (vertex_normal[v0, i] * w0 + vertex_normal[v1, i] * w1) + vertex_normal[v2, i] * w2


class _ScratchPool:
    """Byte buffers kept from one frame to the next for the per-vertex and
    per-triangle scratch arrays.  Fresh memory costs a page fault per page
    on first touch, which for these arrays costs more than the setup that
    fills them; at most SCRATCH_KEEP bytes are kept.  Thread-safe: a buffer
    belongs to one call at a time."""

    def __init__(self):
        self._free: list = []
        self._lock = threading.Lock()

    def take(self, nbytes: int) -> np.ndarray:
        """A (>= nbytes,) uint8 buffer, kept or new."""
        with self._lock:
            fits = [b for b in self._free if b.size >= nbytes]
            if fits:
                buf = min(fits, key=lambda b: b.size)
                self._free = [b for b in self._free if b is not buf]
                return buf
        return np.empty(max(nbytes, 64), np.uint8)

    def give(self, buf: np.ndarray) -> None:
        with self._lock:
            self._free.append(buf)
            self._free.sort(key=lambda b: b.size)
            while sum(b.size for b in self._free) > SCRATCH_KEEP:
                self._free.pop()            # the largest goes first


_SCRATCH = _ScratchPool()


def _spec_bytes(shape, dtype) -> tuple:
    """(bytes of an array of shape and dtype, those bytes rounded up to 64)."""
    size = int(math.prod(shape)) * np.dtype(dtype).itemsize
    return size, -(-size // 64) * 64


def _carve(buf: np.ndarray, specs) -> list:
    """C-contiguous arrays of the (shape, dtype) specs laid out in buf (uint8),
    each starting on a 64-byte boundary."""
    out, offset = [], 0
    for shape, dtype in specs:
        size, padded = _spec_bytes(shape, dtype)
        out.append(buf[offset:offset + size].view(dtype).reshape(shape))
        offset += padded
    return out


def _nbytes(specs) -> int:
    return sum(_spec_bytes(shape, dtype)[1] for shape, dtype in specs)


def _ranges(n: int, n_tasks: int, least: int = 4096) -> list:
    """Contiguous (lo, hi) ranges covering 0..n-1: n_tasks of them, or fewer of at least `least`."""
    step = max(least, -(-n // max(n_tasks, 1)))
    return [(lo, min(lo + step, n)) for lo in range(0, n, step)] or [(0, 0)]


def scan(vertices, projection, faces, hidden, face_material, width, height, clip_faces, out, vertex_attributes,
         map_tasks, n_threads):
    """Rasterize into the G-buffer arrays `out`.

    vertices: (V, 3) float64 eye-space vertices; projection: (4, 4) float64
    eye to clip space; faces: (F, 3) int32; hidden: (F,) bool faces not to
    scan, or None; face_material: (F,) int32.
    clip_faces(clip (V, 4) float64 clip-space vertices, clipped (C,) int32)
    -> ((X, Y, inv_w, z) (Q, 3) float64 each,
    (Q,) int32 original face ids, (Q, 3, 3) float64 corner barycentrics):
    the clipped pieces of those faces (clshade.raster's numpy clipping).
    out: face_id, material_id (H, W) int32, depth (H, W) float32, bary,
    position, normal ((3, H, W), one float dtype; material_id, depth or
    bary None: that plane not made; position None: no attributes made).  vertex_attributes: (positions,
    normals) (V, 3) in that dtype, or None.
    map_tasks(fn, items): [fn(item) for item in items], on a thread pool of
    n_threads threads or not (n_threads 1); band_lists and the scan run one
    task per thread, and the other passes make 4 n_threads pieces of their
    work."""
    buffers = []
    try:
        _scan(vertices, projection, faces, hidden, face_material, width, height, clip_faces, out,
              vertex_attributes, map_tasks, n_threads, buffers)
    finally:
        for buf in buffers:
            _SCRATCH.give(buf)


def _scratch(buffers: list, specs) -> list:
    """Arrays of the (shape, dtype) specs in one pooled buffer, which is
    added to buffers (given back to the pool when the frame is done)."""
    buf = _SCRATCH.take(_nbytes(specs))
    buffers.append(buf)
    return _carve(buf, specs)


def _items_capacity(n_faces: int, n_bands: int) -> int:
    """Band-list entries to make room for before the faces are binned: a
    triangle in 1.5 bands on average, and every band reached twice more
    (band_lists says LISTS_GROW where a frame needs more)."""
    return n_faces + n_faces // 2 + 2 * n_bands


class BandLists:
    """One frame's band lists, their scratch (from the pool, into buffers)
    and the counters band_lists shares its work by: args(go_on) are
    band_lists' arguments.  vertices (V, 3) float64, projection (4, 4)
    float64, faces (F, 3) int32, all C-contiguous; hidden (F,) bool or None."""

    def __init__(self, buffers: list, vertices, projection, faces, hidden, width: int, height: int):
        self.vertices, self.projection, self.faces = vertices, projection, faces
        self.width, self.height = width, height
        n_vertices, n_faces = vertices.shape[0], faces.shape[0]
        self.shift = BAND_SHIFT
        n_bands = (height + (1 << self.shift) - 1) >> self.shift
        self.chunk = PASS_CHUNK
        n_chunks = max(1, -(-n_faces // self.chunk))
        self.codes, self.win, self.kept_face, self.kept_bands, self.clipped, self.items = _scratch(
            buffers, [((n_vertices,), np.uint8), ((n_vertices, 4), np.float64), ((n_faces,), np.int32),
                      ((n_faces,), np.int64), ((n_faces,), np.int32), ((_items_capacity(n_faces, n_bands),), np.int32)])
        self.counts = np.zeros((n_chunks + 1, n_bands), np.int64)   # per chunk and band; last row: the pieces
        self.n_kept = np.zeros(n_chunks, np.int64)
        self.n_clipped = np.zeros(n_chunks, np.int64)
        self.offsets = np.empty(n_bands + 1, np.int64)
        self.starts = np.empty((n_chunks + 1, n_bands), np.int64)
        self.sync = np.zeros(SYNC_SIZE, np.int64)
        self.skip_hidden = hidden is not None
        self.hidden = np.ascontiguousarray(hidden, np.bool_) if self.skip_hidden else np.zeros(1, np.bool_)

    def args(self, go_on: bool) -> tuple:
        return (go_on, self.sync, self.chunk, self.vertices, self.projection, self.width, self.height, self.codes,
                self.win, self.faces, self.hidden, self.skip_hidden, self.shift, self.kept_face, self.kept_bands,
                self.n_kept, self.counts,
                self.n_clipped, self.clipped, self.offsets, self.starts, self.items)

    def go_on(self, buffers: list, clip_faces, map_tasks, n_threads: int):
        """After the first passes (args(False) on every thread): None where
        they made the lists and scanned; else (pieces or None), args(True)
        then ready for the same passes again.  Where faces are to be clipped
        (LISTS_CLIP), pieces is clip_faces(clip (V, 4) float64 clip-space
        vertices, clipped (C,) int32 faces, ascending), whose first item is
        the pieces' (X, Y, inv_w, z) (Q, 3) float64 corners: they are binned
        and filled after each band's faces.  Where the lists need more room
        (LISTS_GROW), it is made and pieces is None."""
        state = self.sync[_LISTS]
        if state == LISTS_READY:
            return None
        if state == LISTS_GROW:
            self.items, = _scratch(buffers, [((int(self.offsets[-1]),), np.int32)])
            return (None,)
        chunk, n_faces = self.chunk, self.faces.shape[0]
        clipped = np.concatenate([self.clipped[c * chunk:c * chunk + n] for c, n in enumerate(self.n_clipped)])
        clip, = _scratch(buffers, [((self.vertices.shape[0], 4), np.float64)])
        map_tasks(lambda r: clip_space(*r, self.vertices, self.projection, clip),
                  _ranges(self.vertices.shape[0], 4 * n_threads))
        pieces = clip_faces(clip, clipped)
        piece_x, piece_y = pieces[0][:2]
        piece_ids = np.empty(piece_x.shape[0], np.int32)
        piece_bands = np.empty(piece_x.shape[0], np.int64)
        n_pieces = bin_pieces(piece_x, piece_y, self.height, self.shift, n_faces, piece_ids, piece_bands,
                              self.counts[-1])
        # band_lists' layout, the pieces after each band's faces
        counts = self.counts
        np.cumsum(counts.sum(axis=0), out=self.offsets[1:])
        self.offsets[0] = 0
        self.starts = self.offsets[None, :-1] + np.cumsum(counts, axis=0) - counts
        if self.offsets[-1] > self.items.shape[0]:
            self.items, = _scratch(buffers, [((int(self.offsets[-1]),), np.int32)])
        fill_band_items(0, n_pieces, piece_ids, piece_bands, self.starts[-1], self.items)
        return (pieces,)


def _scan(vertices, projection, faces, hidden, face_material, width, height, clip_faces, out, vertex_attributes,
          map_tasks, n_threads, buffers):
    lists = BandLists(buffers, vertices, projection, faces, hidden, width, height)
    bary = out["bary"]
    planes = (out["face_id"], out["material_id"] is not None,
              np.zeros((1, 1), np.int32) if out["material_id"] is None else out["material_id"],
              out["depth"] is not None, np.zeros((1, 1), np.float32) if out["depth"] is None else out["depth"],
              bary is not None, np.zeros((3, 1, 1), np.float32) if bary is None else bary)
    band_px = (width << lists.shift) + ROW_LANES     # the slack the masked steps' lanes may reach past the last pixel
    band_specs = [((band_px,), np.float32), ((band_px,), np.int32), ((band_px,), np.int32), ((3, band_px), np.float64)]
    per_thread = {}

    def band_scratch():
        # one set of band buffers per thread, whichever tasks it runs: the next task
        # then finds them in the core's cache
        key = threading.get_ident()
        if key not in per_thread:
            per_thread[key] = _scratch(buffers, band_specs)
        return per_thread[key]

    def task(go_on, pieces):
        # one task per thread: band_lists shares each pass's work out among them, then the
        # thread goes on to the scan (two calls from Python: as one compiled function, LLVM
        # optimised scan_bands again inlined into it, 4-5 s more of a fresh install's compile)
        if band_lists(*lists.args(go_on)):
            scan_bands(lists.sync[_BAND_NEXT:_BAND_NEXT + 1], lists.shift, SMALL_BOX, VECTOR_ROWS, ROW_BOX,
                       lists.offsets, lists.items, faces.shape[0], faces, lists.win, *pieces, face_material,
                       width, height, *planes, *band_scratch())

    def passes(go_on, pieces):
        map_tasks(lambda _: task(go_on, pieces), range(max(1, n_threads)))
    no_pieces = (np.zeros((0, 3)),) * 4 + (np.zeros(0, np.int32), np.zeros((0, 3, 3)))
    passes(False, no_pieces)
    more = lists.go_on(buffers, clip_faces, map_tasks, n_threads)
    if more is not None:
        pieces, = more
        passes(True, no_pieces if pieces is None else (*pieces[0], *pieces[1:]))
    if out["position"] is not None:
        map_tasks(lambda r: interpolate_rows(*r, out["face_id"], bary, faces, *vertex_attributes, out["position"],
                                             out["normal"]), _ranges(height, 4 * n_threads, least=16))
