"""Face and vertex normals of triangle meshes (float64, vectorised)."""
from __future__ import annotations

import numpy as np

from . import rows_compiled, transforms

_CHUNK = 1 << 18        # faces per batch of the vectorised Newell sums
_UNIT_CHUNK = 8192      # rows per batch of unit_rows


def newell_face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Newell normals of triangles, unit length, (M, 3) float64.

    vertices: (N, 3) float64; faces: (M, 3) int.  Newell's sum
    n_x = sum_i (y_i - y_j)(z_i + z_j), j = i + 1 (cyclic), equals the cross
    product for a triangle.  It is evaluated on vertices taken relative to
    each face's first vertex: the sums z_i + z_j would otherwise carry a large
    offset from the origin and cancel it inexactly.  Zero-area faces get a
    zero normal (they must not poison vertex normals).
    """
    n = np.empty((faces.shape[0], 3))
    for start in range(0, faces.shape[0], _CHUNK):    # in chunks: the temporaries hold every corner
        p = vertices[faces[start:start + _CHUNK]]     # (m, 3, 3)
        p = p - p[:, :1, :]
        q = np.roll(p, -1, axis=1)                    # next vertex of each corner
        d = p - q
        s = p + q
        n[start:start + _CHUNK, 0] = np.sum(d[..., 1] * s[..., 2], axis=1)
        n[start:start + _CHUNK, 1] = np.sum(d[..., 2] * s[..., 0], axis=1)
        n[start:start + _CHUNK, 2] = np.sum(d[..., 0] * s[..., 1], axis=1)
    return unit_rows(n)


def vertex_normals(n_vertices: int, faces: np.ndarray, face_normals: np.ndarray) -> np.ndarray:
    """Gouraud's vertex normals: normalised sum of the unit normals of adjacent faces.

    (N, 3) float64.  Degenerate faces contribute zero; a vertex with no usable
    face (or whose normals cancel) gets a zero normal, which lights as ambient only.
    """
    acc = np.zeros((n_vertices, 3))
    for corner in range(3):
        np.add.at(acc, faces[:, corner], face_normals)
    return unit_rows(acc)


def unit_rows(v: np.ndarray, eps: float = 0.0, out: np.ndarray | None = None,
              out_float32: np.ndarray | None = None) -> np.ndarray:
    """Rows of v ((N, 3) finite float64) scaled to unit length; rows no longer
    than eps (default: exactly zero rows) become zero.  Every other row, of
    any magnitude (1e300 or 1e-300 alike), becomes its direction: a row whose
    squares would overflow or lose digits to underflow is first divided by
    its largest component.  For the others the length is np.linalg.norm's,
    bit for bit (sqrt((x x + y y) + z z)), from the columns: a few times
    faster than norm(axis=1) on (N, 3).  Compiled (clshade.rows_compiled)
    where numba is available, else unit_rows_numpy: the same result bit for bit.
    out: a C-contiguous float64 array of v's shape to write (v itself too), or None.
    out_float32: a C-contiguous float32 array of v's shape that also gets
    the result rounded to float32 (in the same pass), or None."""
    v = np.asarray(v, dtype=np.float64)
    compiled = rows_compiled.for_rows(v.shape[0] if v.ndim else 0)
    if compiled is None or v.ndim != 2 or v.shape[1] != 3:
        return rows_compiled.deliver(unit_rows_numpy(v, eps), out, out_float32)
    v = np.ascontiguousarray(v)
    if out is None:
        out = np.empty(v.shape)
    left = np.empty(v.shape[0], bool)
    rounded = out_float32 is not None
    flat32 = (out_float32 if rounded else rows_compiled.NO_ROWS32).reshape(-1)
    if compiled.unit_rows(v.reshape(-1), out.reshape(-1), float(eps), left, flat32, rounded):
        _unit_rows_left(out, left, eps, out_float32)
    return out


def transform_unit_rows(m: np.ndarray, vectors: np.ndarray, eps: float = 0.0, out: np.ndarray | None = None,
                        records: np.ndarray | None = None) -> np.ndarray:
    """unit_rows(transforms.apply_linear(m, vectors), eps): vectors (N, 3)
    float64 times the (3, 3) block of m, scaled to unit length, (N, 3)
    float64; bit for bit that composition.  Compiled as one pass where numba
    is available (the products are not written out and read back).  out: as
    unit_rows (not vectors itself).  records: an (N, rows_compiled.RECORD_WIDTH)
    C-contiguous float32 array whose normal columns (rows_compiled.NORMAL_COLUMN
    on) also get the result rounded to float32 (vertex records,
    SceneGeometry.vertex_records), or None."""
    column = rows_compiled.NORMAL_COLUMN
    vectors = np.asarray(vectors, dtype=np.float64)
    compiled = rows_compiled.for_rows(vectors.shape[0] if vectors.ndim else 0)
    if compiled is None or vectors.ndim != 2 or vectors.shape[1] != 3 or (out is not None and out is vectors):
        result = unit_rows(transforms.apply_rows(m, vectors, 3, affine=False), eps, out=out)
        if records is not None:
            records[:, column:column + 3] = result
        return result
    vectors = np.ascontiguousarray(vectors)
    if out is None:
        out = np.empty(vectors.shape)
    left = np.empty(vectors.shape[0], bool)
    rounded = records is not None
    flat = records.reshape(-1) if rounded else rows_compiled.NO_RECORDS
    if compiled.transform_unit_rows(np.ascontiguousarray(m, np.float64), vectors.reshape(-1), out.reshape(-1),
                                    float(eps), left, flat, rounded):
        _unit_rows_left(out, left, eps, None if records is None else records[:, column:column + 3])
    return out


def _unit_rows_left(out: np.ndarray, left: np.ndarray, eps: float, out_float32) -> None:
    """The rows a compiled pass left (left (N,) bool; their unscaled values
    in out (N, 3)): the numpy code's scaling, rare (squares that would
    overflow or underflow)."""
    rows = np.empty((int(left.sum()), 3))
    _unit_rows_into(out[left], rows, eps)
    out[left] = rows
    if out_float32 is not None:
        out_float32[left] = rows


def unit_rows_numpy(v: np.ndarray, eps: float = 0.0) -> np.ndarray:
    """unit_rows in numpy: the reference for the compiled pass, and its fallback."""
    v = np.asarray(v, dtype=np.float64)
    out = np.empty(v.shape)
    # in chunks of _UNIT_CHUNK rows: the temporaries stay in cache (about twice as fast)
    for start in range(0, v.shape[0], _UNIT_CHUNK):
        _unit_rows_into(v[start:start + _UNIT_CHUNK], out[start:start + _UNIT_CHUNK], eps)
    return out


def _unit_rows_into(c: np.ndarray, o: np.ndarray, eps: float) -> None:
    """unit_rows of the rows c ((n, 3) float64), written into o (the same shape)."""
    x, y, z = c[:, 0], c[:, 1], c[:, 2]
    with np.errstate(over="ignore", under="ignore"):
        length = np.sqrt(x * x + y * y + z * z)
    # lengths in this range came from squares that neither overflowed nor underflowed
    plain = (length > 1e-150) & (length < 1e150)
    np.divide(c, np.where(plain, length, 1.0)[:, None], out=o)
    if not plain.all():
        rows = c[~plain]
        largest = np.max(np.abs(rows), axis=1)
        scaled = rows / np.where(largest > 0, largest, 1.0)[:, None]
        o[~plain] = scaled / np.maximum(np.linalg.norm(scaled, axis=1), 1.0)[:, None]
        length = length.copy()
        length[~plain] = largest            # for the eps test: the largest component
    if eps > 0 or not plain.all():
        o[~(length > eps)] = 0.0
