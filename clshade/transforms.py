"""4x4 homogeneous transforms (OpenGL conventions, float64, column vectors).

The camera looks down -z in eye space; clip space has -w <= x, y, z <= w
inside the view volume.
"""
from __future__ import annotations

import numpy as np

from . import rows_compiled

_CHUNK = 8192         # rows per batch of apply_rows


def scaled_for_length(vec: np.ndarray) -> np.ndarray:
    """vec (float64) times a power of two that brings its largest component
    near 1 where that component lies outside [2^-400, 2^400], else vec as it
    is.  The scaling is exact, so a direction taken from the result (a
    length, a cross product) has the same bits as from vec wherever vec's own
    squares neither overflow (1e308) nor underflow (1e-300)."""
    largest = np.max(np.abs(vec))
    if 2.0 ** -400 <= largest <= 2.0 ** 400 or not 0 < largest < np.inf:
        return vec
    return np.ldexp(vec, -int(np.frexp(largest)[1]))


def look_at(eye: np.ndarray, at: np.ndarray, up: np.ndarray) -> np.ndarray:
    """View matrix (4, 4) float64 taking world points to eye space (eye at the origin)."""
    f = at - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, scaled_for_length(up))       # an up of 1e308 or 1e-300 too
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection (4, 4) float64 (gluPerspective)."""
    t = 1.0 / np.tan(np.radians(fov_y_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0] = t / aspect
    m[1, 1] = t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orthographic(half_height: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL orthographic projection (glOrtho) of a symmetric volume, (4, 4) float64."""
    m = np.eye(4)
    m[0, 0] = 1.0 / (half_height * aspect)
    m[1, 1] = 1.0 / half_height
    m[2, 2] = -2.0 / (far - near)
    m[2, 3] = -(far + near) / (far - near)
    return m


def transform_points(m: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply an affine (4, 4) matrix to (N, 3) points; returns (N, 3) float64.

    Row r of the result is ((x m[r,0] + y m[r,1]) + z m[r,2]) + m[r,3], every
    operation rounded (see apply_rows)."""
    return apply_rows(m, points, 3, affine=True)


def apply_linear(m: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """vectors (N, 3) times the (3, 3) matrix m (v @ m.T), (N, 3) float64:
    ((x m[r,0] + y m[r,1]) + z m[r,2]), every operation rounded."""
    return apply_rows(m, vectors, 3, affine=False)


def apply_rows(m: np.ndarray, points: np.ndarray, rows: int, affine: bool, out: np.ndarray | None = None,
               out_float32: np.ndarray | None = None) -> np.ndarray:
    """(N, rows) float64: component r is ((x m[r,0] + y m[r,1]) + z m[r,2]),
    plus m[r,3] when affine (a point with w = 1), for points (N, 3).

    A fixed order of rounded operations, not a BLAS product: BLAS sums in an
    order that depends on the machine and its thread count (so results could
    differ by an ulp between them), and on a loaded machine its threads cost
    far more than these few passes over the columns.  The compiled
    rasterizer evaluates the clip-space product in this same order.
    Compiled (clshade.rows_compiled) where numba is available, else
    apply_rows_numpy: the same result bit for bit.  out: an (N, rows)
    C-contiguous float64 array to write (e.g. from an ArrayPool), or None.
    out_float32: an (N, 3) C-contiguous float32 array that also gets the
    result rounded to float32 (rows 3, affine; made in the same pass, while
    the values are in registers), or None."""
    compiled = rows_compiled.for_rows(len(points))
    if compiled is None or (out_float32 is not None and not (rows == 3 and affine)):
        return rows_compiled.deliver(apply_rows_numpy(m, points, rows, affine), out, out_float32)
    p = np.ascontiguousarray(points, dtype=np.float64)
    m = np.ascontiguousarray(m, dtype=np.float64)
    if out is None:
        out = np.empty((p.shape[0], rows))
    rounded = out_float32 is not None
    compiled.apply_rows(m, p, out, rows, affine, out_float32 if rounded else rows_compiled.NO_ROWS32, rounded)
    return out


def apply_rows_numpy(m: np.ndarray, points: np.ndarray, rows: int, affine: bool) -> np.ndarray:
    """apply_rows in numpy: the reference for the compiled pass, and its fallback."""
    p = np.asarray(points, dtype=np.float64)
    m = np.asarray(m, dtype=np.float64)
    n = p.shape[0]
    out = np.empty((n, rows))
    # in chunks, so that the temporaries stay in cache (twice as fast as whole columns)
    tmp = np.empty(min(n, _CHUNK))
    part = np.empty(min(n, _CHUNK))
    for start in range(0, n, _CHUNK):
        q = p[start:start + _CHUNK]
        k = q.shape[0]
        t, pt = tmp[:k], part[:k]
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        for r in range(rows):
            np.multiply(x, m[r, 0], out=t)
            t += np.multiply(y, m[r, 1], out=pt)
            t += np.multiply(z, m[r, 2], out=pt)
            if affine:
                t += m[r, 3]
            out[start:start + k, r] = t
    return out


def normal_matrix(model_view: np.ndarray) -> np.ndarray:
    """Inverse-transpose of the upper 3x3 of the model-view matrix, (3, 3) float64.

    Normals transformed by it stay perpendicular to surfaces under non-uniform
    scaling (ModelView itself is only right for rigid motions)."""
    return np.linalg.inv(model_view[:3, :3]).T


def translation(offset) -> np.ndarray:
    """(4, 4) float64 translation by offset (3,)."""
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def scaling(factors) -> np.ndarray:
    """(4, 4) float64 scaling; factors is a number or (3,) per axis."""
    m = np.eye(4)
    m[:3, :3] = np.diag(np.broadcast_to(np.asarray(factors, dtype=np.float64), (3,)))
    return m


def rotation(angle_deg: float, axis) -> np.ndarray:
    """(4, 4) float64 rotation by angle_deg about axis (3,) (right-handed, Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    a = scaled_for_length(a)          # an axis of 1e300 or 1e-300 has a length of inf or 0
    a = a / np.linalg.norm(a)
    t = np.radians(angle_deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * (k @ k)
    return m
