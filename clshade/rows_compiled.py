"""Compiled (numba) versions of the per-vertex row passes every frame makes
before it rasterizes: clshade.transforms.apply_rows (eye-space positions and
normals) and clshade.normals.unit_rows (renormalised normals).

Each repeats the numpy code's float64 operations in its order, one rounded
operation at a time (fastmath off, so no multiply-add is fused): the results
are the numpy functions' bit for bit (tests/test_rows_compiled.py).  The
numpy code stays as the reference and the fallback: `kernels()` is None when
numba cannot be imported or cannot compile, and the callers then run it.
The callers ask `for_rows`, which does not wait for the compilation: the
first frame of a fresh install runs the numpy passes while a thread of
their own compiles these (about 2.4 s from scratch), and later frames run
them compiled, with the same results.

Why: at 518k triangles (260k vertices) these passes took about a fifth of a
1080p frame in numpy (temporaries per column and per chunk); compiled, they
are one pass over the rows.
"""
from __future__ import annotations

import os
import threading
from typing import NamedTuple

import numpy as np

from . import fallback

#: Fewest rows for which the callers use the compiled passes: below it numpy
#: takes about 0.25 ms or less a frame, and a mesh that small should not pay the
#: compilation (about a second on a fresh install, before numba's cache holds it).
#: Measured (eye_space_geometry of a UV sphere, AMD EPYC): numpy against
#: compiled 0.26 / 0.20 ms at 1.9k vertices, 0.51 / 0.21 at 7.9k, 1.74 / 0.45 at
#: 32k (32768 before: a 32k-vertex sphere's frames took numpy's 1.3 ms more).
MIN_ROWS = 4096

#: The float32 output of apply_rows and unit_rows when none is wanted
#: (rounded=False): the compiled signature takes an array either way.
NO_ROWS32 = np.empty((1, 3), np.float32)

#: Floats per vertex record (clshade.geometry.SceneGeometry.vertex_records):
#: eye-space position x y z, normal x y z, two zeros: one aligned 32-byte load
#: per corner in the lighting kernel (kernels/shade_pixels.cl).  The compiled
#: passes below write it with this stride.
RECORD_WIDTH = 8
POSITION_COLUMN = 0
NORMAL_COLUMN = 3
#: Rows per chunk of transform_unit_rows (its scratch columns stay in L1: 128 rows of
#: three float64 columns are 3 KB; 128 to 2048 measured alike within noise)
UNIT_CHUNK = 128

#: The flat records of eye_points and transform_unit_rows when none are made.
NO_RECORDS = np.empty(RECORD_WIDTH, np.float32)

_LOCK = threading.Lock()
_STATE: dict = {}


def _build():
    import numba

    jit = numba.njit(cache=True, nogil=True, fastmath=False, error_model="numpy")

    @jit
    def apply_rows(m, p, out, rows, affine, out32, rounded):
        # component r: ((x m[r,0] + y m[r,1]) + z m[r,2]) (+ m[r,3]), as
        # transforms.apply_rows.  The common case (3 components, affine or not) is written out
        # with the matrix in scalars: the loop over rows then has no inner loop or branch,
        # and LLVM vectorises it.  rounded (affine only): out32 (N, 3) float32 gets the
        # result rounded to float32 too, while it is in registers.
        if rows == 3:
            m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
            m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
            m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
            if affine and rounded:
                for i in range(p.shape[0]):
                    x, y, z = p[i, 0], p[i, 1], p[i, 2]
                    a = ((x * m00 + y * m01) + z * m02) + m03
                    b = ((x * m10 + y * m11) + z * m12) + m13
                    c = ((x * m20 + y * m21) + z * m22) + m23
                    out[i, 0] = a
                    out[i, 1] = b
                    out[i, 2] = c
                    out32[i, 0] = a
                    out32[i, 1] = b
                    out32[i, 2] = c
            elif affine:
                for i in range(p.shape[0]):
                    x, y, z = p[i, 0], p[i, 1], p[i, 2]
                    out[i, 0] = ((x * m00 + y * m01) + z * m02) + m03
                    out[i, 1] = ((x * m10 + y * m11) + z * m12) + m13
                    out[i, 2] = ((x * m20 + y * m21) + z * m22) + m23
            else:
                for i in range(p.shape[0]):
                    x, y, z = p[i, 0], p[i, 1], p[i, 2]
                    out[i, 0] = (x * m00 + y * m01) + z * m02
                    out[i, 1] = (x * m10 + y * m11) + z * m12
                    out[i, 2] = (x * m20 + y * m21) + z * m22
            return
        for i in range(p.shape[0]):
            x, y, z = p[i, 0], p[i, 1], p[i, 2]
            for r in range(rows):
                t = x * m[r, 0]
                t = t + y * m[r, 1]
                t = t + z * m[r, 2]
                if affine:
                    t = t + m[r, 3]
                out[i, r] = t

    @jit
    def unit_rows(c, o, eps, left, o32, rounded):
        # rows whose squares stay in range, as normals._unit_rows_into; the others
        # (lengths outside (1e-150, 1e150)) are marked in left and written back as they
        # were (o may be c itself: the numpy code then reads them from there), for the
        # numpy code, which also overwrites their float32 rows; returns how many.
        # c, o (3N,) float64 and o32 (3N,) float32 are the (N, 3) rows' flat views:
        # with the row stride known to be 3, and without branches (every row divided,
        # the result selected), LLVM vectorises the loop; a zero or out-of-range length
        # divides to inf or NaN, which the selects drop.  rounded: o32 gets the rows
        # rounded to float32 too.
        count = 0
        for i in range(left.shape[0]):
            x, y, z = c[3 * i], c[3 * i + 1], c[3 * i + 2]
            length = np.sqrt(x * x + y * y + z * z)
            plain = (length > 1e-150) & (length < 1e150)
            keep = length > eps
            a = (x / length if keep else 0.0) if plain else x
            b = (y / length if keep else 0.0) if plain else y
            d = (z / length if keep else 0.0) if plain else z
            left[i] = not plain
            count += not plain
            o[3 * i] = a
            o[3 * i + 1] = b
            o[3 * i + 2] = d
            if rounded:
                o32[3 * i] = a
                o32[3 * i + 1] = b
                o32[3 * i + 2] = d
        return count

    @jit
    def eye_points(m, p, out, rec, rounded, limit, z_limit):
        # apply_rows(m, p, 3, affine=True) on the flat (3N,) views of (N, 3) rows p and
        # out, counting in the same pass the rows with a coordinate not within +-limit
        # (NaN included) and the rows whose z exceeds z_limit: what the eye-space pass
        # checks next, without reading the rows again.  Counts are integer sums, which
        # LLVM vectorises.  rounded: rec, the flat view of (N, RECORD_WIDTH) float32
        # vertex records, gets the rows rounded to float32 in its columns 0..2 and
        # zeros in its last two.
        m00, m01, m02, m03 = m[0, 0], m[0, 1], m[0, 2], m[0, 3]
        m10, m11, m12, m13 = m[1, 0], m[1, 1], m[1, 2], m[1, 3]
        m20, m21, m22, m23 = m[2, 0], m[2, 1], m[2, 2], m[2, 3]
        outside = 0
        beyond = 0
        for i in range(p.shape[0] // 3):
            x, y, z = p[3 * i], p[3 * i + 1], p[3 * i + 2]
            a = ((x * m00 + y * m01) + z * m02) + m03
            b = ((x * m10 + y * m11) + z * m12) + m13
            c = ((x * m20 + y * m21) + z * m22) + m23
            out[3 * i] = a
            out[3 * i + 1] = b
            out[3 * i + 2] = c
            if rounded:
                r = RECORD_WIDTH * i + POSITION_COLUMN
                rec[r] = a
                rec[r + 1] = b
                rec[r + 2] = c
                rec[RECORD_WIDTH * i + 6] = 0.0
                rec[RECORD_WIDTH * i + 7] = 0.0
            outside += not ((abs(a) <= limit) & (abs(b) <= limit) & (abs(c) <= limit))
            beyond += c > z_limit
        return outside, beyond

    @jit
    def transform_unit_rows(m, p, o, eps, left, rec, rounded):
        # unit_rows of apply_rows(m, p, 3, affine=False) in one pass: each row of p
        # (3N,) float64 (flat (N, 3) rows) times the (3, 3) block of m, in
        # transforms.apply_rows' order, then scaled as unit_rows scales it, into o (3N,)
        # (not p).  Rows whose length is out of range get the product itself and a mark
        # in left, for the numpy code; returns how many.  rounded: rec, the flat view of
        # (N, RECORD_WIDTH) float32 records, gets the rows rounded in its normal columns.
        # In chunks of UNIT_CHUNK rows: the arithmetic into contiguous scratch columns,
        # a loop LLVM vectorises (four rows per division and square root: written as one
        # loop with the stores to o and rec it stayed scalar, 2.2 ms for 260k rows
        # against 1.2-1.6), then the columns out to o, rec and left.
        m00, m01, m02 = m[0, 0], m[0, 1], m[0, 2]
        m10, m11, m12 = m[1, 0], m[1, 1], m[1, 2]
        m20, m21, m22 = m[2, 0], m[2, 1], m[2, 2]
        count = 0
        n = left.shape[0]
        col_a = np.empty(UNIT_CHUNK)
        col_b = np.empty(UNIT_CHUNK)
        col_d = np.empty(UNIT_CHUNK)
        col_left = np.empty(UNIT_CHUNK, np.bool_)
        for start in range(0, n, UNIT_CHUNK):
            k = min(UNIT_CHUNK, n - start)
            rows = p[3 * start:3 * (start + k)]
            for j in range(k):
                u, v, w = rows[3 * j], rows[3 * j + 1], rows[3 * j + 2]
                x = (u * m00 + v * m01) + w * m02
                y = (u * m10 + v * m11) + w * m12
                z = (u * m20 + v * m21) + w * m22
                length = np.sqrt(x * x + y * y + z * z)
                plain = (length > 1e-150) & (length < 1e150)
                keep = length > eps
                col_a[j] = (x / length if keep else 0.0) if plain else x
                col_b[j] = (y / length if keep else 0.0) if plain else y
                col_d[j] = (z / length if keep else 0.0) if plain else z
                col_left[j] = not plain
            out = o[3 * start:3 * (start + k)]
            for j in range(k):
                out[3 * j] = col_a[j]
                out[3 * j + 1] = col_b[j]
                out[3 * j + 2] = col_d[j]
            if rounded:
                records = rec[RECORD_WIDTH * start:RECORD_WIDTH * (start + k)]
                for j in range(k):
                    r = RECORD_WIDTH * j + NORMAL_COLUMN
                    records[r] = col_a[j]
                    records[r + 1] = col_b[j]
                    records[r + 2] = col_d[j]
            marks = left[start:start + k]
            for j in range(k):
                marks[j] = col_left[j]
                count += col_left[j]
        return count

    @jit
    def turned_away(normal, offset, size, point, scale, subtract, out):
        # geometry.hidden_back_faces' test, row by row in its order of operations:
        # towards = offset - n.point (perspective) or n.point (orthographic);
        # turned away when towards > 1e-9 (size scale)
        p0, p1, p2 = point[0], point[1], point[2]
        for i in range(normal.shape[0]):
            t = normal[i, 0] * p0
            t = t + normal[i, 1] * p1
            t = t + normal[i, 2] * p2
            towards = offset[i] - t if subtract else t
            out[i] = towards > 1e-9 * (size[i] * scale)

    @jit
    def to_planes(rows, out):
        # (N, 3) float64 rows -> (3, N) planes of out's dtype: rows.T.astype(out.dtype), one pass
        for i in range(rows.shape[0]):
            out[0, i] = rows[i, 0]
            out[1, i] = rows[i, 1]
            out[2, i] = rows[i, 2]

    @jit
    def within(a, limit):
        # whether every value of a (N, 3) has |value| <= limit (NaN: no)
        for i in range(a.shape[0]):
            for k in range(3):
                if not abs(a[i, k]) <= limit:
                    return False
        return True

    # compile (or load from numba's cache) now, for the signatures frames use
    f64 = np.float64
    apply_rows(np.eye(4), np.zeros((1, 3), f64), np.empty((1, 3), f64), 3, True, NO_ROWS32, False)
    unit_rows(np.ones(3, f64), np.empty(3, f64), 0.0, np.empty(1, np.bool_), NO_ROWS32.reshape(-1), False)
    eye_points(np.eye(4), np.zeros(3, f64), np.empty(3, f64), NO_RECORDS, False, 1.0, 0.0)
    transform_unit_rows(np.eye(3), np.ones(3, f64), np.empty(3, f64), 0.0, np.empty(1, np.bool_), NO_RECORDS, False)
    turned_away(np.ones((1, 3), f64), np.ones(1, f64), np.ones(1, f64), np.zeros(3, f64), 1.0, True,
                np.empty(1, np.bool_))
    within(np.zeros((1, 3), f64), 1.0)
    for real in (np.float32, np.float64):
        to_planes(np.zeros((1, 3), f64), np.empty((3, 1), real))
    return Kernels(apply_rows, eye_points, unit_rows, transform_unit_rows, turned_away, to_planes, within)


class Kernels(NamedTuple):
    """The compiled passes (signatures as in _build)."""
    apply_rows: object
    eye_points: object
    unit_rows: object
    transform_unit_rows: object
    turned_away: object
    to_planes: object
    within: object


def planes(rows: np.ndarray, dtype, arrays=None) -> np.ndarray:
    """(3, N) C-contiguous array of dtype (float32 or float64) holding
    rows.T ((N, 3) float64): what a kernel reads per coordinate.  arrays: an
    ArrayPool for the result, or None."""
    dtype = np.dtype(dtype)
    n = rows.shape[0]
    compiled = for_rows(n)
    if compiled is None or dtype not in (np.float32, np.float64):
        return np.ascontiguousarray(rows.T, dtype=dtype)
    out = np.empty((3, n), dtype) if arrays is None else arrays.empty((3, n), dtype)
    compiled.to_planes(np.ascontiguousarray(rows, np.float64), out)
    return out


def deliver(result: np.ndarray, out, out_float32) -> np.ndarray:
    """A numpy pass's (N, 3) float64 result where the caller of
    transforms.apply_rows or normals.unit_rows asked for it: written into out
    (or None: result itself) and, rounded, into out_float32 (N, 3) float32
    (or None).  Returns the float64 rows."""
    if out is not None:
        out[...] = result
        result = out
    if out_float32 is not None:
        out_float32[...] = result
    return result


def for_rows(n: int) -> Kernels | None:
    """The compiled passes for n rows, from MIN_ROWS rows on and once they
    are ready (compiled_soon), else None: the caller then runs its numpy
    code, which gives the same results bit for bit."""
    if n < MIN_ROWS:
        return None
    return compiled_soon(_STATE, _LOCK, _build, "compiled vertex transforms", "the same results")


def kernels() -> Kernels | None:
    """The compiled passes, or None (after one warning per process) where
    numba cannot be imported or cannot compile them."""
    return compiled_once(_STATE, _LOCK, _build, "compiled vertex transforms", "the same results")


_STARTING = threading.Lock()


def compiled_soon(state: dict, lock, build, what: str, same: str):
    """compiled_once(state, lock, build, what, same)'s result where it is
    there, without waiting for it: the first call (in each process: a forked
    child has none of its parent's threads) starts compiled_once on a thread
    of its own and returns None, as do the calls made before it has
    finished; the caller runs its numpy code meanwhile, which gives `same`.
    A compilation from scratch takes seconds, a load from numba's cache a
    few tenths: either way a frame does not wait.  The thread is not a
    daemon: a program that ends sooner still leaves numba's cache filled
    for the next one."""
    if "kernels" in state:
        return state["kernels"]
    with _STARTING:
        if state.get("compiling_in") != os.getpid():
            state["compiling_in"] = os.getpid()
            threading.Thread(target=compiled_once, args=(state, lock, build, what, same),
                             name="clshade-compile").start()
    return state.get("kernels")


def compiled_once(state: dict, lock, build, what: str, same: str):
    """build()'s result, made once and kept in state["kernels"] (under lock),
    or None, after one RuntimeWarning naming `what` and why, where it raises
    (numba missing, a compile error, a cache it cannot use): the caller
    then runs its numpy code, which gives `same`."""
    with lock:
        if "kernels" not in state:
            try:
                state["kernels"] = build()
            except Exception as exc:      # ImportError, numba's errors, a cache it cannot use
                state["kernels"] = None
                fallback.warn_compiled_unusable(what, f"numpy ({same})", exc, stacklevel=4)
        return state["kernels"]
