"""Host rasterizer: eye-space triangles to a G-buffer.

rasterize(..., backend="numba"), the default, runs this module's front end
(clip-space projection, clipping) and clshade.raster_compiled's kernels;
backend="numpy" runs this module's vectorised numpy code, the readable
reference.  Both follow the conventions below and give the same G-buffer,
bit for bit.

Conventions (OpenGL's):
- pixel (x, y) has its centre at (x + 0.5, y + 0.5); row 0 is the top row;
- screen positions are snapped to 1/256 pixel and edge functions are
  evaluated exactly (integers held in float64, all below 2**53), with the
  top-left fill rule, so two triangles sharing an edge cover each pixel along
  it exactly once (no cracks, no double coverage);
- triangles are clipped against the near plane (and, only when they reach far
  outside the screen, against a guard band) before projection; the far plane
  and the depth range are applied per fragment;
- barycentrics are perspective-correct and always refer to the original
  mesh face, also for clipped pieces;
- depth is window depth in [0, 1] (float32); ties are broken towards the lower
  face id, so equal input gives a bitwise identical G-buffer.
Both sides of a triangle are rasterized, except back faces that provably
cannot be seen: those of a closed mesh lying wholly beyond the near plane
(SceneGeometry.hidden_faces; see clshade.geometry.hidden_back_faces).

How (the numpy back end; each step vectorised): vertices are projected once and classified by
outcodes; faces are set up in blocks (edge functions at the box origin,
depth plane); each row of a triangle gets its covered span exactly from the
three edge functions (no per-pixel inside tests); spans become fragments
with (depth, face) keys; np.minimum.at resolves depth; the winners' planes
are interpolated.  Blocks run on a thread pool (numpy releases the GIL in
these array operations); the result does not depend on the thread count.
"""
from __future__ import annotations

import itertools
import os
import threading
import weakref
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from . import arrays as _arrays
from . import fallback
from .clip import clip_triangles
from .errors import ValidationError
from .geometry import SceneGeometry
from .settings import RASTERIZERS
from .transforms import apply_rows

SUBPIXEL = 256          # fixed-point steps per pixel (8 sub-pixel bits, as GPUs use)
GUARD_BAND = 8.0        # NDC extent kept unclipped; beyond it triangles are clipped
CHUNK_ROWS = 1 << 16         # spans scanned per vectorised batch: temporaries stay in cache
CHUNK_FRAGMENTS = 1 << 17    # fragments (and winners) per vectorised batch
BLOCK_FACES = 1 << 15   # faces set up and scanned together (one task of the thread pool) ...
MIN_BLOCK_FACES = 32    # ... or fewer, down to this, so that every thread gets several blocks
EMPTY = -1              # face id / material id of a pixel no triangle covers
BACKENDS = RASTERIZERS   # rasterize(backend=...): "numba", compiled (the default), or "numpy", this module's code

# Outcodes of a clip-space point: outside one side of the view volume, or
# beyond the guard band (the triangle is then clipped before projection).
OUT_RIGHT, OUT_LEFT, OUT_TOP, OUT_BOTTOM, OUT_FAR, OUT_NEAR, OUT_GUARD = (1 << i for i in range(7))
OUT_VOLUME = OUT_RIGHT | OUT_LEFT | OUT_TOP | OUT_BOTTOM | OUT_FAR | OUT_NEAR


class GBuffer:
    """Per-pixel surface data of one frame.

    face_id: (H, W) int32 index into the scene's concatenated faces, -1 = empty.
    material_id: (H, W) int32 object/material index, -1 = empty; may be left
    to its first use, given face_material ((F,) int32, the material of each
    face), as face_material[face_id] where covered: a one-object frame's
    lighting kernel reads face ids instead.
    depth: (H, W) float32 window depth in [0, 1]; 1 where empty; may be left
    to `later_depth` (a callable returning it), which runs on first use:
    no shading mode reads it (the outline kernel and shadow maps do).
    position_planes, normal_planes, bary_planes: (3, H, W) float32 (float64 for
    double precision) planes: eye-space position, interpolated (unnormalised)
    eye-space normal, perspective-correct barycentrics of the original face.
    Zero where empty.  The same data as (H, W, 3) views: position, normal,
    barycentric.

    Position and normal planes are interpolated from the barycentric planes
    and the face's vertex values in the planes' dtype, (b0 v0 + b1 v1) + b2 v2
    with every operation rounded (no fused multiply-add), so the host and the
    device (shade_barycentrics, kernels/shade_pixels.cl) make them bit for bit the same.  They may
    be left to `interpolate` (a callable returning both), which runs on first
    use: Gouraud and flat shading do not read them, and per-pixel shading
    interpolates on the device.  The barycentric planes may be left to
    `barycentrics` (a callable returning them) in the same way: flat shading
    reads only face ids.  bary_background_unset: the rasterizer left the
    barycentric planes unwritten where face_id is -1 (both back ends do: a
    frame's kernels read them only where covered, or discard what they
    read elsewhere, and at 3840x2160 zeroing them took 2-3 ms of a 37 ms
    raster); bary_planes zeroes those pixels on its first use, so every
    reader of it sees zeros there, and bary_planes_where_covered gives the
    planes as they are.  dtype: the planes' float type.  rasterizer: the
    backend that made it ("numba", "numpy"; "" when not made by rasterize):
    a "numba" call rasterizes with numpy while the compiled kernels are
    still compiling (the same G-buffer, bit for bit)."""

    def __init__(self, face_id, material_id, depth, position_planes=None, normal_planes=None,
                 bary_planes=None, *, interpolate=None, barycentrics=None, dtype=None, rasterizer: str = "",
                 face_material=None, later_depth=None, bary_background_unset: bool = False):
        if material_id is None and face_material is None:
            raise TypeError("GBuffer: give material_id, or face_material")
        if depth is None and later_depth is None:
            raise TypeError("GBuffer: give depth, or later_depth")
        if bary_planes is None and barycentrics is None:
            raise TypeError("GBuffer: give bary_planes, or barycentrics")
        if (position_planes is None) != (normal_planes is None) or (position_planes is None and interpolate is None):
            raise TypeError("GBuffer: give position_planes and normal_planes, or interpolate")
        if bary_planes is None and dtype is None:
            raise TypeError("GBuffer: give dtype with barycentrics")
        self.face_id = face_id
        self._material_id = material_id
        self._face_material = None if material_id is not None else face_material
        self._depth = depth
        self._later_depth = None if depth is not None else later_depth
        self.dtype = np.dtype(bary_planes.dtype if bary_planes is not None else dtype)
        self._bary = bary_planes
        self._barycentrics = barycentrics
        self._bary_background_unset = bool(bary_background_unset)
        self._attributes = None if position_planes is None else (position_planes, normal_planes)
        self._interpolate = interpolate
        self.rasterizer = rasterizer
        self._lock = threading.RLock()          # the attributes' interpolation reads bary_planes

    @property
    def material_id(self) -> np.ndarray:
        """(H, W) int32 material index per pixel, -1 where empty (made on first
        use when the rasterizer left it: face_material[face_id])."""
        with self._lock:
            if self._material_id is None:
                # page-aligned, as the planes a rasterizer writes (a relit frame wraps it in a buffer)
                covered = self.face_id >= 0
                ids = _arrays.aligned_empty(self.face_id.shape, np.int32)
                ids.fill(-1)
                ids[covered] = self._face_material[self.face_id[covered]]
                self._material_id = ids
                self._face_material = None
            return self._material_id

    @property
    def depth(self) -> np.ndarray:
        """(H, W) float32 window depth, 1 where empty.  A G-buffer made
        without it (rasterize(..., depth=False), as a frame without an outline
        makes it) makes it on first use by rasterizing the scene again: the
        same plane bit for bit, for the cost of a raster."""
        with self._lock:
            if self._depth is None:
                self._depth = self._later_depth()
                self._later_depth = None            # let the geometry go
            return self._depth

    @property
    def bary_planes(self) -> np.ndarray:
        """(3, H, W) barycentric planes, zero where empty.  A G-buffer made
        without them (a flat frame's) makes them on first use by rasterizing
        the whole scene again, which gives the planes bit for bit but costs a
        full raster."""
        with self._lock:
            planes = self.bary_planes_where_covered
            if self._bary_background_unset:
                # the zeros the rasterizer left out, where no kernel needed them
                np.copyto(planes, 0, where=(self.face_id < 0)[None])
                self._bary_background_unset = False
            return planes

    @property
    def bary_planes_where_covered(self) -> np.ndarray:
        """(3, H, W) barycentric planes whose values are defined where
        face_id >= 0 only (elsewhere: whatever the arrays held, unless
        bary_planes has been read), made as bary_planes makes them but
        never zeroed: for the kernels and passes that read barycentrics at
        covered pixels only, or discard what they read elsewhere."""
        with self._lock:
            if self._bary is None:
                self._bary = self._barycentrics()
                self._barycentrics = None           # let the geometry go
                # made by a rasterize call: its own G-buffer's public planes, zeros included
                self._bary_background_unset = False
            return self._bary

    def _attribute_planes(self) -> tuple:
        with self._lock:
            if self._attributes is None:
                self._attributes = tuple(self._interpolate())
                self._interpolate = None            # let the geometry go
            return self._attributes

    def __getstate__(self):
        # pickled with every plane made (no lock, no closure over the geometry)
        state = dict(self.__dict__, _attributes=self._attribute_planes(), _interpolate=None,
                     _bary=self.bary_planes, _barycentrics=None, _bary_background_unset=False,
                     _material_id=self.material_id, _face_material=None,
                     _depth=self.depth, _later_depth=None)
        del state["_lock"]
        return state

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._lock = threading.RLock()

    @property
    def pending(self) -> frozenset:
        """The planes not made yet, which their first use will make: a subset
        of {"position", "normal", "barycentric", "depth"} (empty when all are
        held; the material plane, made from face ids, is not counted)."""
        with self._lock:
            attributes = {"position", "normal"} if self._attributes is None else set()
            return frozenset(attributes | ({"barycentric"} if self._bary is None else set())
                             | ({"depth"} if self._depth is None else set()))

    @property
    def position_planes(self) -> np.ndarray:
        return self._attribute_planes()[0]

    @property
    def normal_planes(self) -> np.ndarray:
        return self._attribute_planes()[1]

    def check_arrays(self, n_faces: int, n_materials: int, name: str = "gbuffer") -> None:
        """Raise ValidationError unless the planes this G-buffer holds fit a
        scene of n_faces faces and n_materials materials: face_id (H, W)
        int32 in [-1, n_faces); material_id (H, W) int32 in [-1,
        n_materials) (face_material (F,) int32 when it is made later);
        depth (H, W) float32, finite, in [0, 1]; every plane held (3, H, W)
        of the G-buffer's dtype, finite, barycentrics in [0, 1].  Planes
        left to a later callable are not made here.  The kernels index face
        data by face id and read every plane as the dtype says, unchecked:
        a G-buffer built by hand gets these checks (clshade.render's
        check_gbuffer) before any kernel runs."""
        fid = self.face_id
        if not isinstance(fid, np.ndarray) or fid.dtype != np.int32 or fid.ndim != 2:
            raise ValidationError(f"{name}.face_id: expected an (H, W) int32 array, got "
                                  f"{_describe_array(fid)}")
        shape = fid.shape
        _check_ids(f"{name}.face_id", fid, n_faces, "faces")
        with self._lock:
            material, face_material, depth = self._material_id, self._face_material, self._depth
            # the checks read every pixel: planes left unwritten where empty are zeroed first
            bary = self.bary_planes if self._bary is not None else None
            planes = [("bary_planes", bary)] + list(zip(("position_planes", "normal_planes"),
                                                        self._attributes or (None, None)))
        if material is not None:
            if not isinstance(material, np.ndarray) or material.dtype != np.int32 or material.shape != shape:
                raise ValidationError(f"{name}.material_id: expected a {shape} int32 array like face_id, got "
                                      f"{_describe_array(material)}")
            _check_ids(f"{name}.material_id", material, n_materials, "materials")
        elif face_material is not None:
            face_material = np.asarray(face_material)
            if face_material.dtype != np.int32 or face_material.shape != (n_faces,):
                raise ValidationError(f"{name}: face_material: expected ({n_faces},) int32, got "
                                      f"{_describe_array(face_material)}")
            _check_ids(f"{name}: face_material", face_material, n_materials, "materials")
        if depth is not None:
            if not isinstance(depth, np.ndarray) or depth.dtype != np.float32 or depth.shape != shape:
                raise ValidationError(f"{name}.depth: expected a {shape} float32 array, got {_describe_array(depth)}")
            if not (np.all(depth >= 0.0) and np.all(depth <= 1.0)):       # NaN fails both
                raise ValidationError(f"{name}.depth: expected window depths in [0, 1] (1 where empty)")
        for plane_name, plane in planes:
            if plane is None:
                continue
            if not isinstance(plane, np.ndarray) or plane.dtype != self.dtype or plane.shape != (3,) + shape:
                raise ValidationError(f"{name}.{plane_name}: expected a {(3,) + shape} {self.dtype.name} array "
                                      f"(the G-buffer's dtype), got {_describe_array(plane)}")
            if plane_name == "bary_planes":
                if not (np.all(plane >= -1e-6) and np.all(plane <= 1.0 + 1e-6)):
                    raise ValidationError(f"{name}.bary_planes: expected finite barycentrics in [0, 1]")
            elif not np.all(np.isfinite(plane)):
                raise ValidationError(f"{name}.{plane_name}: expected finite values")

    @property
    def height(self) -> int:
        return self.face_id.shape[0]

    @property
    def width(self) -> int:
        return self.face_id.shape[1]

    @property
    def covered(self) -> np.ndarray:
        """(H, W) bool: pixels some triangle covers."""
        return self.face_id >= 0

    @property
    def position(self) -> np.ndarray:
        """(H, W, 3) view of position_planes."""
        return np.moveaxis(self.position_planes, 0, -1)

    @property
    def normal(self) -> np.ndarray:
        """(H, W, 3) view of normal_planes."""
        return np.moveaxis(self.normal_planes, 0, -1)

    @property
    def barycentric(self) -> np.ndarray:
        """(H, W, 3) view of bary_planes."""
        return np.moveaxis(self.bary_planes, 0, -1)


def _describe_array(a) -> str:
    return f"an array {a.dtype} {a.shape}" if isinstance(a, np.ndarray) else type(a).__name__


def _check_ids(name: str, ids: np.ndarray, n: int, what: str) -> None:
    if ids.size and (ids.min() < -1 or ids.max() >= n):
        raise ValidationError(f"{name}: expected -1 (empty) or ids of this scene's {n} {what}, got "
                              f"{int(ids.min())} .. {int(ids.max())}")


def _frustum_codes(clip: np.ndarray) -> np.ndarray:
    """(...,) uint8 outcode of clip-space points (..., 4): bits OUT_* below."""
    x, y, z, w = (clip[..., i] for i in range(4))
    code = np.zeros(clip.shape[:-1], dtype=np.uint8)
    limit = GUARD_BAND * w
    for bit, outside in ((OUT_RIGHT, x > w), (OUT_LEFT, x < -w), (OUT_TOP, y > w), (OUT_BOTTOM, y < -w),
                         (OUT_FAR, z > w), (OUT_NEAR, z < -w),
                         (OUT_GUARD, (np.abs(x) > limit) | (np.abs(y) > limit))):
        code |= np.where(outside, bit, 0).astype(np.uint8)
    return code


def _project(clip: np.ndarray, width: int, height: int):
    """Window coordinates of clip-space points (..., 4) float64.

    Returns X, Y: fixed-point pixel coordinates (1/SUBPIXEL px) held as
    integer-valued float64 (exact: |X|, |Y| < 2**23 inside the guard band);
    inv_w: 1 / w; z: NDC depth.  Points with w <= 0 give non-finite values;
    only triangles that are clipped first ever contain them."""
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_w = 1.0 / clip[..., 3]
        X = np.rint((clip[..., 0] * inv_w + 1.0) * (0.5 * width) * SUBPIXEL)
        Y = np.rint((1.0 - clip[..., 1] * inv_w) * (0.5 * height) * SUBPIXEL)
        z = clip[..., 2] * inv_w
    return X, Y, inv_w, z


def _classify(codes: np.ndarray):
    """Per face from its corners' outcodes (F, 3) uint8: (simple, needs_clip) bool (F,).

    Rejected: all three corners outside one side of the view volume.  Needs
    clipping: a corner in front of the near plane or beyond the guard band."""
    every = codes[:, 0] & codes[:, 1] & codes[:, 2]
    some = codes[:, 0] | codes[:, 1] | codes[:, 2]
    keep = (every & OUT_VOLUME) == 0
    needs_clip = keep & ((some & (OUT_NEAR | OUT_GUARD)) != 0)
    return keep & ~needs_clip, needs_clip


def _clip_pieces(tri_clip: np.ndarray, face: np.ndarray):
    """Clip triangles (P, 3, 4) against the near plane and the guard band.

    Returns (pieces_clip (Q, 3, 4), pieces_bary (Q, 3, 3), pieces_face (Q,))."""
    c = tri_clip
    b = np.broadcast_to(np.eye(3), (c.shape[0], 3, 3)).copy()
    f = face
    planes = ((0, 0, 1, 1),                      # near: z >= -w
              (-1, 0, 0, GUARD_BAND), (1, 0, 0, GUARD_BAND),
              (0, -1, 0, GUARD_BAND), (0, 1, 0, GUARD_BAND))
    for plane in planes:
        if c.shape[0] == 0:
            break
        c, b, f = clip_triangles(c, b, f, np.asarray(plane, dtype=np.float64))
    return c, b, f


@dataclass
class _RasterTriangles:
    """Screen-space setup of the triangles to scan, after clipping.

    Per-edge and per-corner quantities are tuples of three (T,) arrays (edge
    i is opposite corner i).  Fixed-point quantities are integer-valued
    float64, every one below 2**53, so their sums and products are exact."""
    face: np.ndarray        # (T,) int32 original face id
    bary_map: np.ndarray    # (T - n_simple, 3, 3) corner barycentrics of clipped pieces
    n_simple: int           # triangles [0, n_simple) map corners to face corners directly
    inv_w: tuple            # 1 / w per corner (perspective correction)
    area: np.ndarray        # (T,) twice the area, positive (fixed point)
    e0: tuple               # edge functions E_i at the box's first pixel centre, minus the fill-rule bias
    bias: tuple             # 0 or 1: a pixel is covered iff E_i >= bias_i for all i (top-left rule)
    step_x: tuple           # change of E_i per pixel to the right
    step_y: tuple           # change of E_i per pixel down
    z0: np.ndarray          # (T,) float64 NDC depth at the box's first pixel centre
    zx: np.ndarray          # (T,) its change per pixel right
    zy: np.ndarray          # (T,) and down
    x0: np.ndarray          # (T,) int64 pixel bounding box, first column and row
    y0: np.ndarray
    bw: np.ndarray          # (T,) int64 box width and height in pixels (height 0: covers nothing)
    bh: np.ndarray


def _setup(X, Y, inv_w, z, face, bary_map, n_simple: int, width: int, height: int) -> _RasterTriangles:
    """Edge functions, boxes and depth planes of triangles given by their
    corners' window coordinates (tuples of three (T,) arrays, see _project)."""
    area = (X[1] - X[0]) * (Y[2] - Y[0]) - (Y[1] - Y[0]) * (X[2] - X[0])
    sign = np.where(area > 0, 1.0, -1.0)     # orient every triangle so that its inside is E > 0
    half = SUBPIXEL // 2
    x0 = np.maximum(np.ceil((np.minimum(np.minimum(X[0], X[1]), X[2]) - half) / SUBPIXEL), 0)
    x1 = np.minimum(np.floor((np.maximum(np.maximum(X[0], X[1]), X[2]) - half) / SUBPIXEL), width - 1)
    y0 = np.maximum(np.ceil((np.minimum(np.minimum(Y[0], Y[1]), Y[2]) - half) / SUBPIXEL), 0)
    y1 = np.minimum(np.floor((np.maximum(np.maximum(Y[0], Y[1]), Y[2]) - half) / SUBPIXEL), height - 1)
    # Zero-area triangles cover no pixel centre, and neither does one whose
    # box holds none: they get no rows (and are never looked at again).
    empty = (area == 0) | (x1 < x0) | (y1 < y0)
    ox = x0 * SUBPIXEL + half
    oy = y0 * SUBPIXEL + half
    e0, bias, step_x, step_y = [], [], [], []
    for i in range(3):
        a, b = (i + 1) % 3, (i + 2) % 3
        dx = (X[b] - X[a]) * sign
        dy = (Y[b] - Y[a]) * sign
        # Top-left rule (y down): a top edge is horizontal going +x, a left edge goes up (-y).
        bias.append(np.where((dy < 0) | ((dy == 0) & (dx > 0)), 0.0, 1.0))
        # E_i(p) = dy_i (X_a - px) - dx_i (Y_a - py), at the box's first pixel centre
        e0.append(dy * (X[a] - ox) - dx * (Y[a] - oy) - bias[i])
        step_x.append(-dy * SUBPIXEL)
        step_y.append(dx * SUBPIXEL)
    area = np.abs(area)
    with np.errstate(divide="ignore", invalid="ignore"):    # empty triangles: never used
        inv_area = 1.0 / area
        # window-space depth plane: z = sum_i E_i z_i / A
        z0 = ((e0[0] + bias[0]) * z[0] + (e0[1] + bias[1]) * z[1] + (e0[2] + bias[2]) * z[2]) * inv_area
        zx = (step_x[0] * z[0] + step_x[1] * z[1] + step_x[2] * z[2]) * inv_area
        zy = (step_y[0] * z[0] + step_y[1] * z[1] + step_y[2] * z[2]) * inv_area
    return _RasterTriangles(
        face=face, bary_map=bary_map, n_simple=n_simple, inv_w=tuple(inv_w), area=area,
        e0=tuple(e0), bias=tuple(bias), step_x=tuple(step_x), step_y=tuple(step_y), z0=z0, zx=zx, zy=zy,
        x0=x0.astype(np.int64), y0=y0.astype(np.int64),
        bw=np.where(empty, 0, x1 - x0 + 1).astype(np.int64), bh=np.where(empty, 0, y1 - y0 + 1).astype(np.int64))


_NO_BOUND = 2.0 ** 60     # added to a span bound that does not apply


@dataclass
class _SpanBounds:
    """Per triangle, how each edge bounds the covered span of a row.

    On local row r, edge i is E_i(c) = e0_i + step_y_i r + step_x_i c >= 0 in
    the local column c.  An edge with step_x > 0 gives c >= -floor(.. / |step_x|)
    (a left bound), one with step_x < 0 gives c <= floor(.. / |step_x|) (a right
    bound); `no_left`/`no_right` are _NO_BOUND where an edge gives no such bound.
    A horizontal edge (step_x = 0) bounds whole rows instead: the rows that
    can hold pixels are first_row .. first_row + n_rows - 1."""
    div: tuple              # |step_x_i|, 1 where 0
    no_left: tuple
    no_right: tuple
    first_row: np.ndarray   # (T,) float64
    n_rows: np.ndarray      # (T,) int64 rows from first_row that can hold pixels


def _span_bounds(t: _RasterTriangles) -> _SpanBounds:
    div, no_left, no_right = [], [], []
    first = np.zeros(t.bh.shape)
    last = t.bh - 1.0
    with np.errstate(divide="ignore", invalid="ignore"):     # degenerate triangles have no rows anyway
        for e, sx, sy in zip(t.e0, t.step_x, t.step_y):
            horizontal = sx == 0
            div.append(np.where(horizontal, 1.0, np.abs(sx)))
            no_left.append(np.where(sx > 0, 0.0, _NO_BOUND))
            no_right.append(np.where(sx < 0, 0.0, _NO_BOUND))
            if horizontal.any():
                # E = e + sy r >= 0 (sy != 0): r >= -e / sy or r <= e / -sy; exact floors as in _spans
                safe = np.where(horizontal, sy, 1.0)
                first = np.maximum(first, np.where(horizontal & (sy > 0), -np.floor(e / safe), 0.0))
                last = np.minimum(last, np.where(horizontal & (sy < 0), np.floor(e / -safe), np.inf))
    n_rows = np.maximum(last - first + 1, 0).astype(np.int64)
    return _SpanBounds(div=tuple(div), no_left=tuple(no_left), no_right=tuple(no_right),
                       first_row=first, n_rows=n_rows)


def _spans(t: _RasterTriangles, s: _SpanBounds, pick, row):
    """First and last covered local column (float64) of the local rows `row`
    of the triangles pick(array) selects (broadcastable to row's shape).

    With integer-valued operands below 2**44 and |step_x| a multiple of
    SUBPIXEL, the correctly rounded quotient never crosses an integer, so
    floor() of it is the exact integer bound."""
    lo = np.zeros(row.shape)
    hi = pick(t.bw) - 1.0
    for i in range(3):
        f = np.floor((pick(t.e0[i]) + pick(t.step_y[i]) * row) / pick(s.div[i]))
        lo = np.maximum(lo, -f - pick(s.no_left[i]))
        hi = np.minimum(hi, f + pick(s.no_right[i]))
    return lo, hi


FIRST_PASS_ROWS = 4     # rows of every triangle scanned by the first pass (dense meshes: most)


def _rows(t: _RasterTriangles):
    """Covered spans of every triangle, row by row.

    Returns (tri, row, first, count) int64 arrays, one entry per non-empty
    span, in no particular order: triangle, local row, first local column,
    pixels.  Rows are scanned in passes over blocks (rows, triangles): the
    first pass takes the first FIRST_PASS_ROWS rows of every triangle, each
    later pass the next rows (doubling) of the triangles that have them."""
    s = _span_bounds(t)
    out = []
    n = t.face.size
    start_row, k = 0, FIRST_PASS_ROWS
    todo = None                                  # None: all triangles, as slices (no gather)
    while True:
        if todo is None:
            step = max(1, CHUNK_ROWS // k)
            chunks = [slice(i, min(i + step, n)) for i in range(0, n, step)]
        else:
            todo = todo[s.n_rows[todo] > start_row]
            chunks = np.array_split(todo, -(-todo.size * k // CHUNK_ROWS)) if todo.size else []
        for chunk in chunks:
            # blocks are (rows, triangles): numpy's inner loops then run along the triangles
            pick = lambda a: a[chunk][None, :]      # noqa: E731 - per triangle, broadcast over the block's rows
            local = (start_row + np.arange(k, dtype=np.float64))[:, None]
            row = pick(s.first_row) + local
            lo, hi = _spans(t, s, pick, row)
            keep = np.flatnonzero((local < pick(s.n_rows)) & (lo <= hi))
            n_tri = row.shape[1]
            tri = keep % n_tri + chunk.start if isinstance(chunk, slice) else chunk[keep % n_tri]
            lo, hi = lo.reshape(-1)[keep], hi.reshape(-1)[keep]
            out.append((tri, row.reshape(-1)[keep], lo, hi - lo + 1))
        if todo is None:
            todo = np.flatnonzero(s.n_rows > k)
        start_row += k
        k = start_row
        if todo.size == 0:
            break
    if not out:
        z = np.zeros(0, np.int64)
        return z, z, z, z
    return tuple(np.concatenate(parts).astype(np.int64) for parts in zip(*out))


def _run_index(counts: np.ndarray) -> np.ndarray:
    """np.repeat(np.arange(n), counts) for counts >= 1, by a scatter and a
    cumulative sum: those release the GIL, np.repeat does not."""
    marks = np.zeros(int(counts.sum()), dtype=np.int64)
    marks[np.cumsum(counts[:-1])] = 1
    return np.cumsum(marks)


def _fragments(t: _RasterTriangles, width: int):
    """Covered pixels of every triangle: (pixel index, depth-and-face key, triangle).

    Spans are expanded to pixels in batches of about CHUNK_FRAGMENTS; depth
    is the triangle's depth plane at the pixel centre (fragments outside
    the depth range [-1, 1] are dropped)."""
    tri, row, first, count = _rows(t)
    ends = np.cumsum(count)
    pix_parts, key_parts, tri_parts = [], [], []
    begin = 0
    while begin < tri.size:
        base = ends[begin] - count[begin]
        stop = max(int(np.searchsorted(ends, base + CHUNK_FRAGMENTS, side="right")), begin + 1)
        sl = slice(begin, stop)
        cnt = count[sl]
        tr = tri[sl]
        # per span: its first pixel, the depth there and the face; then per pixel: offset along the span
        pix0 = (t.y0[tr] + row[sl]) * width + t.x0[tr] + first[sl]
        z_first = t.z0[tr] + t.zy[tr] * row[sl] + t.zx[tr] * first[sl]
        span = _run_index(cnt)
        offset = np.arange(span.size, dtype=np.int64) - (ends[sl] - cnt - base)[span]
        z = z_first[span] + t.zx[tr][span] * offset
        pix = pix0[span] + offset
        frag_tri = tr.astype(np.int32)[span]
        frag_face = t.face[tr][span]
        in_depth = (z >= -1.0) & (z <= 1.0)
        if not in_depth.all():
            z, pix, frag_tri, frag_face = z[in_depth], pix[in_depth], frag_tri[in_depth], frag_face[in_depth]
        depth = ((z + 1.0) * 0.5).astype(np.float32)
        # Positive float32 bit patterns sort like the floats: the key orders by
        # depth first, then by face id, so ties resolve deterministically.
        key = (depth.view(np.uint32).astype(np.uint64) << np.uint64(32)) | frag_face.astype(np.uint64)
        pix_parts.append(pix.astype(np.int32))      # int32: images stay below 2**31 pixels
        key_parts.append(key)
        tri_parts.append(frag_tri)
        begin = stop
    if not pix_parts:
        return np.zeros(0, np.int32), np.zeros(0, np.uint64), np.zeros(0, np.int32)
    return np.concatenate(pix_parts), np.concatenate(key_parts), np.concatenate(tri_parts)


@dataclass
class _Projected:
    """Vertices in clip space and window coordinates, faces sorted by how
    they reach the screen."""
    clip: np.ndarray        # (V, 4) float64
    window: tuple           # X, Y, inv_w, z: (V,) each (see _project)
    simple: np.ndarray      # (S,) int32 faces projected as they are, ascending
    clipped: np.ndarray     # (C,) int32 faces clipped first, ascending


def _clip_space(geometry: SceneGeometry, projection: np.ndarray) -> np.ndarray:
    """(V, 4) float64 clip-space vertices: projection (4, 4) times (x, y, z, 1),
    ((x p[r,0] + y p[r,1]) + z p[r,2]) + p[r,3] per component, every operation
    rounded (clshade.transforms.apply_rows; raster_compiled.project_window
    computes the same, in the same order)."""
    return apply_rows(projection, geometry.vertices, 4, affine=True)


def _project_vertices(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int,
                      skip_hidden: bool = True) -> _Projected:
    clip = _clip_space(geometry, projection)
    simple, needs_clip = _classify(_frustum_codes(clip)[geometry.faces])
    if skip_hidden and geometry.hidden_faces is not None:
        # back faces that cannot be seen (geometry.hidden_back_faces) are not scanned
        simple &= ~geometry.hidden_faces
        needs_clip &= ~geometry.hidden_faces
    return _Projected(clip=clip, window=_project(clip, width, height),
                      simple=np.flatnonzero(simple).astype(np.int32),
                      clipped=np.flatnonzero(needs_clip).astype(np.int32))


def _scan(geometry: SceneGeometry, v: _Projected, faces: slice, width: int, height: int):
    """Set up and scan the faces in the index range `faces` (clipping those
    that need it): (setup, pixel index, key, triangle) of every fragment."""
    lo, hi = faces.start, faces.stop
    simple = v.simple[np.searchsorted(v.simple, lo):np.searchsorted(v.simple, hi)]
    clipped = v.clipped[np.searchsorted(v.clipped, lo):np.searchsorted(v.clipped, hi)]
    corners = [geometry.faces[simple, i].astype(np.intp) for i in range(3)]      # intp: no index conversions
    pieces_clip, pieces_bary, pieces_face = _clip_pieces(v.clip[geometry.faces[clipped]], clipped)
    piece_win = _project(pieces_clip, width, height)           # (Q, 3) each
    X, Y, inv_w, z = (tuple(np.concatenate([w[corners[i]], p[:, i]]) for i in range(3))
                      for w, p in zip(v.window, piece_win))
    face = np.concatenate([simple, pieces_face]).astype(np.int32)
    t = _setup(X, Y, inv_w, z, face, pieces_bary, simple.size, width, height)
    return (t, *_fragments(t, width))


def raster_threads() -> int:
    """Threads the rasterizer uses by default: the CPUs this process may run
    on (CLSHADE_RASTER_THREADS overrides), at most 8."""
    env = os.environ.get("CLSHADE_RASTER_THREADS", "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise ValueError(f"CLSHADE_RASTER_THREADS: expected a positive integer, got {env!r}") from None
    try:
        n = len(os.sched_getaffinity(0))
    except AttributeError:              # not on Linux
        n = os.cpu_count() or 1
    return max(1, min(n, 8))


def _thread_count(threads: int | None) -> int:
    """threads as asked (at least 1), or raster_threads() for None."""
    return raster_threads() if threads is None else max(1, int(threads))


# Thread pools kept between calls, per worker count (starting the threads of a
# new pool costs about half a millisecond a call): {threads: (process id, pool)}.
_POOLS: dict = {}
_POOLS_LOCK = threading.Lock()
_WORKER_PREFIX = "clshade-raster"


class _Workers(ThreadPoolExecutor):
    """A thread pool that says how many workers it has (_map sizes its work by it)."""

    def __init__(self, workers: int, **kwargs):
        super().__init__(workers, **kwargs)
        self.workers = workers


@contextmanager
def _pool(threads: int, tasks: int = 2):
    """A thread pool of threads - 1 workers while the block runs (_map's
    caller is the other thread), or None where it would not help (one
    thread, or fewer than two tasks).  The pool is shared by every call
    (concurrent ones too: no task waits for a task that has not started),
    except from a task of that pool itself, which gets one of its own
    (waiting on the shared one there could wait for ever), and after a fork
    (the child has none of the parent's threads)."""
    if threads <= 1 or tasks <= 1:
        yield None
        return
    if threading.current_thread().name.startswith(_WORKER_PREFIX):
        with _Workers(threads - 1) as pool:
            yield pool
        return
    with _POOLS_LOCK:
        pid, pool = _POOLS.get(threads, (None, None))
        if pid != os.getpid():
            pool = _Workers(threads - 1, thread_name_prefix=_WORKER_PREFIX)
            _POOLS[threads] = (os.getpid(), pool)
    yield pool


def _map(pool: _Workers | None, fn, items) -> list:
    """[fn(item) for item in items], on the pool's threads and the caller's
    when there is a pool.  The caller takes items too, rather than waiting:
    its thread is already running, where a worker takes tens of
    microseconds to wake, and it is one of the threads the pool was sized
    for.  Returns once every item is done, even when one raised (then the
    first error is raised): the items may write into buffers the caller
    reuses after."""
    items = list(items)
    if pool is None or len(items) <= 1:
        return [fn(item) for item in items]
    results = [None] * len(items)
    taken = itertools.count()       # next() on it is atomic: each item goes to one thread

    def take_items():
        for i in iter(taken.__next__, None):
            if i >= len(items):
                return
            results[i] = fn(items[i])
    helpers = [pool.submit(take_items) for _ in range(min(pool.workers, len(items) - 1))]
    error = None
    try:
        take_items()
    except BaseException as exc:    # noqa: B036 -- raised below, once the helpers are done
        error = exc
    for helper in helpers:
        try:
            helper.result()
        except BaseException as exc:    # noqa: B036
            error = error or exc
    if error is not None:
        raise error
    return results


def _face_blocks(n_faces: int, threads: int) -> list:
    """Contiguous face ranges: BLOCK_FACES each, smaller when that would
    leave threads idle (four per thread: blocks differ in work)."""
    size = max(MIN_BLOCK_FACES, min(BLOCK_FACES, -(-n_faces // (4 * threads)))) if threads > 1 else BLOCK_FACES
    return [slice(k, min(k + size, n_faces)) for k in range(0, max(n_faces, 1), size)]


def _scan_blocks(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int, blocks, pool,
                 skip_hidden: bool = True):
    """Scan the faces in blocks (in parallel when there is a pool: numpy
    releases the GIL in the array operations used here, and block-sized
    temporaries stay in cache).  Returns a list of (setup, pixel index, key,
    triangle) per block."""
    v = _project_vertices(geometry, projection, width, height, skip_hidden)
    return _map(pool, lambda faces: _scan(geometry, v, faces, width, height), blocks)


def coverage_count(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) int32: how many triangles cover each pixel centre, before the depth
    test (a diagnostic: a closed mesh seen from outside gives an even count)."""
    count = np.zeros(width * height, dtype=np.int64)
    for _, pix, _, _ in _scan_blocks(geometry, projection, width, height,
                                     _face_blocks(geometry.n_faces, 1), None, skip_hidden=False):
        count += np.bincount(pix, minlength=width * height)
    return count.astype(np.int32).reshape(height, width)


def _barycentric_weights(t: _RasterTriangles) -> tuple:
    """Per triangle and corner: E_i at pixel (0, 0) of the image (exact: every
    term is integer-valued and below 2**53), and 1 / (w_i A), so that the
    perspective-correct q_i = E_i / (w_i A) (see _write_winners)."""
    with np.errstate(divide="ignore"):           # empty triangles win no pixel
        x0, y0 = t.x0.astype(np.float64), t.y0.astype(np.float64)
        return ([e + b - sx * x0 - sy * y0 for e, b, sx, sy in zip(t.e0, t.bias, t.step_x, t.step_y)],
                [w / t.area for w in t.inv_w])


def _write_winners(t: _RasterTriangles, weights: tuple, pix: np.ndarray, tri: np.ndarray,
                   geometry: SceneGeometry, width: int, out: dict, *, barycentrics: bool,
                   attributes: bool) -> None:
    """Fill the G-buffer at pixels pix (one batch), won by triangles tri of t.

    weights: _barycentric_weights(t) (None without barycentrics).  out: the
    flat G-buffer arrays (face_id, material_id: (H*W,) int32, material_id
    None where not made; planes: three
    (3, H*W) arrays: position, normal, barycentric, None where not made) and,
    with attributes, the geometry's face corners and vertex attributes as
    columns (see _interpolate_at).  barycentrics: write the barycentric
    planes (flat shading reads face ids only); attributes: also the position
    and normal planes (needs barycentrics)."""
    planes = out["planes"]
    # indices as intp once: numpy converts any other index type on every use
    p_w, t_w = pix.astype(np.intp), tri.astype(np.intp)
    face = t.face[t_w]
    out["face_id"][p_w] = face
    face = face.astype(np.intp)
    if out["material_id"] is not None:
        out["material_id"][p_w] = geometry.face_material[face]
    if not barycentrics:
        return
    e_image, q_scale = weights
    # pixel column and row, exactly, in float64 (pixel indices are below 2**31:
    # the correctly rounded quotient's floor is the integer quotient)
    pix_f = p_w.astype(np.float64)
    py = np.floor(pix_f / width)
    px = pix_f - py * width
    # perspective-correct barycentrics (exact edge functions), then mapped to the original face
    q = [(e_image[i][t_w] + t.step_x[i][t_w] * px + t.step_y[i][t_w] * py) * q_scale[i][t_w] for i in range(3)]
    total = q[0] + q[1] + q[2]
    bary = [qi / total for qi in q]
    clipped = np.flatnonzero(t_w >= t.n_simple)
    if clipped.size:
        mapped = np.einsum("ni,nij->nj", np.stack([b[clipped] for b in bary], axis=1),
                           t.bary_map[t_w[clipped] - t.n_simple])
        for i in range(3):
            bary[i][clipped] = mapped[:, i]
    # the stored barycentrics: rounded to the planes' dtype, the attributes interpolated from those
    bary = [b.astype(planes[2].dtype, copy=False) for b in bary]
    if attributes:
        _interpolate_at(out, p_w, face, bary)
    for i in range(3):
        planes[2][i, p_w] = bary[i]


def _interpolate_at(out: dict, pix: np.ndarray, face: np.ndarray, bary: list) -> None:
    """Position and normal planes at pixels pix (intp) from their faces (intp)
    and barycentrics (three (n,) arrays of the planes' dtype):
    (b_0 v_0 + b_1 v_1) + b_2 v_2 per component, every operation rounded to
    the planes' dtype.  That is the G-buffer's definition of these planes,
    which the device kernel shade_barycentrics computes bit for bit the same.

    out: "planes" (position, normal, ...: (3, H*W) each), "face_columns"
    (three (F,) intp corner ids), "vertex_columns" (positions, normals: three
    (V,) components each, the planes' dtype)."""
    corners = [f[face] for f in out["face_columns"]]
    for plane, values in zip(out["planes"], out["vertex_columns"]):
        for c in range(3):
            v = values[c]
            plane[c, pix] = v[corners[0]] * bary[0] + v[corners[1]] * bary[1] + v[corners[2]] * bary[2]


def _attribute_columns(geometry: SceneGeometry, dtype) -> dict:
    return {"face_columns": [geometry.faces[:, i].astype(np.intp) for i in range(3)],
            "vertex_columns": [[np.ascontiguousarray(values[:, c], dtype=dtype) for c in range(3)]
                               for values in (geometry.vertices, geometry.vertex_normals)]}


def interpolate_attributes(geometry: SceneGeometry, face_id: np.ndarray, bary_planes: np.ndarray,
                           threads: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Position and normal planes ((3, H, W) each, bary_planes' dtype) of a
    G-buffer from its face ids (H, W) and barycentric planes (3, H, W): what
    rasterize(..., attributes=False) leaves for later."""
    h, w = face_id.shape
    n_pix = h * w
    dtype = bary_planes.dtype
    out = {"planes": [np.zeros((3, n_pix), dtype=dtype) for _ in range(2)], **_attribute_columns(geometry, dtype)}
    pix = np.flatnonzero(face_id.reshape(-1) >= 0)
    flat_face, flat_bary = face_id.reshape(-1), bary_planes.reshape(3, -1)

    def batch(start):
        p = pix[start:start + CHUNK_FRAGMENTS]
        _interpolate_at(out, p, flat_face[p].astype(np.intp), [flat_bary[i, p] for i in range(3)])
    starts = range(0, pix.size, CHUNK_FRAGMENTS)
    with _pool(_thread_count(threads), len(starts)) as pool:
        _map(pool, batch, starts)
    return tuple(plane.reshape(3, h, w) for plane in out["planes"])


def rasterize(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int,
              dtype=np.float32, threads: int | None = None, attributes: bool = True,
              barycentrics: bool = True, backend: str = "numba", arrays: _arrays.ArrayPool | None = None,
              material_ids: bool = True, depth: bool = True) -> GBuffer:
    """Rasterize eye-space geometry into a G-buffer.

    geometry: the scene in eye space; projection: (4, 4) float64 eye-to-clip;
    width, height: image size in pixels; dtype: float type of the G-buffer planes;
    threads: worker threads (None: raster_threads()).  The G-buffer does not
    depend on the number of threads.  attributes: interpolate the position and
    normal planes now; False leaves them to the first use
    (interpolate_attributes).  Both give the same planes, bit for bit: made
    from the stored (dtype) barycentric planes, in dtype arithmetic.
    barycentrics: False leaves the barycentric planes (and with them the
    attributes) to the first use too, which rasterizes again: the G-buffer
    is deterministic, so they are the planes this call would have made.
    backend: "numba" (the default: clshade.raster_compiled, compiled once and
    cached on disk, on a thread of its own: until it is ready, "numpy"; where
    numba cannot be used, one warning and "numpy"; GBuffer.rasterizer says
    which made it) or
    "numpy" (this module's vectorised code, the readable reference).  Both
    give the same G-buffer, bit for bit.
    arrays: where the G-buffer's arrays come from (None: clshade.arrays.DEFAULT):
    arrays of earlier G-buffers that nothing refers to any more are reused,
    which saves the page faults of fresh memory.
    material_ids: False leaves the material_id plane to its first use
    (GBuffer.material_id, from face ids and geometry.face_material): a
    one-object frame's lighting kernel reads face ids, and neither backend
    then writes the plane.  The same plane either way.
    depth: False leaves the depth plane to its first use (GBuffer.depth),
    which rasterizes again: no shading mode reads it, and at 1920x1080 it
    is 8 MB the rasterizer need not write.  The same plane either way.
    """
    if backend not in BACKENDS:
        raise ValidationError(f"backend: expected one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
    if not barycentrics and attributes:
        raise ValueError("rasterize: attributes=True needs barycentrics=True")
    arrays = _arrays.DEFAULT if arrays is None else arrays
    if backend == "numba":
        compiled = _compiled_backend(dtype if barycentrics else np.float32, attributes)
        if compiled is not None:
            return _rasterize_compiled(compiled, geometry, projection, width, height, dtype, threads,
                                       attributes, barycentrics, arrays, material_ids, depth)
    n_pix = width * height
    empty = arrays.empty

    def filled(shape, dtype, value):
        a = empty(shape, dtype)
        a.fill(value)
        return a
    threads = _thread_count(threads)
    face_blocks = _face_blocks(geometry.n_faces, threads)
    with _pool(threads) as pool:
        blocks = _scan_blocks(geometry, projection, width, height, face_blocks, pool)
        # Depth test: the smallest (depth, face) key per pixel wins.  Equal keys
        # mean the same face, so every pixel has one winner, in one block.
        zbuf = filled(n_pix, np.uint64, np.iinfo(np.uint64).max)
        for _, pix, key, _ in blocks:
            np.minimum.at(zbuf, pix, key)
        out = {"face_id": filled(n_pix, np.int32, EMPTY),
               "material_id": filled(n_pix, np.int32, EMPTY) if material_ids else None,
               # position, normal, barycentric (the first two only when made now)
               # (the barycentric plane is written where covered only: GBuffer.bary_planes zeroes the rest)
               "planes": [empty((3, n_pix), dtype) if k == 2 and barycentrics else
                          filled((3, n_pix), dtype, 0) if attributes else None for k in range(3)],
               **(_attribute_columns(geometry, dtype) if attributes else {})}

        def claim(block):
            t, pix, key, tri = block
            won = key == zbuf[pix]
            return t, _barycentric_weights(t) if barycentrics else None, pix[won], tri[won]

        # The winners' planes in batches, whichever blocks they come from: a
        # few large triangles (one block) still keep every thread busy.
        batches = [(t, weights, pix[k:k + CHUNK_FRAGMENTS], tri[k:k + CHUNK_FRAGMENTS])
                   for t, weights, pix, tri in _map(pool, claim, blocks)
                   for k in range(0, pix.size, CHUNK_FRAGMENTS)]
        _map(pool, lambda batch: _write_winners(*batch, geometry, width, out, barycentrics=barycentrics,
                                                attributes=attributes), batches)
    depth_plane = None
    if depth:
        depth_plane = filled(n_pix, np.float32, 1)
        np.copyto(depth_plane, (zbuf >> np.uint64(32)).astype(np.uint32).view(np.float32),
                  where=out["face_id"] >= 0)
        depth_plane = depth_plane.reshape(height, width)
    del zbuf                    # back to the pool
    planes = [None if plane is None else plane.reshape(3, height, width) for plane in out["planes"]]
    face_id = out["face_id"].reshape(height, width)
    later_bary = None if barycentrics else \
        (lambda: rasterize(geometry, projection, width, height, dtype, threads, attributes=False,
                           backend="numpy", material_ids=False, depth=False).bary_planes)
    gb = GBuffer(face_id=face_id,
                 material_id=None if out["material_id"] is None else out["material_id"].reshape(height, width),
                 face_material=None if material_ids else np.ascontiguousarray(geometry.face_material, np.int32),
                 depth=depth_plane, position_planes=planes[0],
                 normal_planes=planes[1], bary_planes=planes[2], dtype=dtype, barycentrics=later_bary,
                 interpolate=None if attributes else _LaterAttributes(geometry, threads), rasterizer="numpy",
                 bary_background_unset=barycentrics,
                 later_depth=None if depth else _later_depth(geometry, projection, width, height, threads, "numpy"))
    if not attributes:
        gb._interpolate.gbuffer = weakref.ref(gb)
    return gb


def _later_depth(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int, threads,
                 backend: str):
    """A G-buffer's `later_depth` callable: its depth plane, by rasterizing
    again (face ids and depth only; the G-buffer is deterministic)."""
    return lambda: rasterize(geometry, projection, width, height, np.float32, threads, attributes=False,
                             barycentrics=False, backend=backend, material_ids=False).depth


class _LaterAttributes:
    """A G-buffer's `interpolate` callable: its position and normal planes
    from its face ids and barycentric planes (interpolate_attributes), on
    first use.  It refers to the G-buffer weakly (gbuffer: a weakref set
    once the G-buffer is made): a G-buffer must not be part of a reference
    cycle, so that its arrays go back to their pool (clshade.arrays) as soon
    as the last reference to them goes, not at the next cyclic collection."""

    def __init__(self, geometry: SceneGeometry, threads: int | None):
        self.geometry = geometry
        self.threads = threads
        self.gbuffer = None

    def __call__(self):
        gb = self.gbuffer()
        return interpolate_attributes(self.geometry, gb.face_id, gb.bary_planes, self.threads)


# The compiled back end per (planes' dtype name, attributes): clshade.raster_compiled
# once its kernels are compiled (or loaded from numba's cache), None where they
# cannot be, or a _Compiling while a thread compiles them.
_COMPILED: dict = {}
_COMPILED_LOCK = threading.Lock()
# How long the call that starts the kernels' compilation waits for them where
# numba's on-disk cache holds them (a load: a few tenths of a second) before it
# rasterizes with numpy instead; a compilation from scratch (seconds) is not
# waited for.  None: wait for either, whatever it takes.
COMPILE_WAIT_S: float | None = 2.0


class _Compiling:
    """A compilation of the compiled back end's kernels in progress, on a
    thread of its own: `done` is set once `module` (the ready module, or
    None) and `error` (why not) are."""

    def __init__(self):
        self.done = threading.Event()
        self.module = None
        self.error: Exception | None = None

    def run(self, compiled, dtype, attributes: bool) -> None:
        try:
            _warm_up(compiled, dtype, attributes)
            self.module = compiled
        except Exception as exc:        # numba's errors, or a cache it cannot write or read
            self.error = exc
        finally:
            self.done.set()


def _compiled_backend(dtype, attributes: bool = False):
    """clshade.raster_compiled with its kernels ready for planes of dtype,
    with or without the position and normal planes, or None: while they
    compile, and after one warning (per process) where numba cannot be
    imported or cannot compile.

    The kernels compile on a thread of their own (a fresh install takes
    seconds; a later process loads numba's cache), started by the first
    call for them, which waits up to COMPILE_WAIT_S for a load from the
    cache and not at all for a compilation; until they are ready, rasterize
    uses the numpy code, which gives the same G-buffer bit for bit.
    The thread is not a daemon: a program that ends sooner still leaves the
    cache filled for the next one."""
    key = (np.dtype(dtype).name, attributes)
    wait = 0.0
    with _COMPILED_LOCK:
        state = _COMPILED.get(key, _Compiling)
        if state is _Compiling:                 # not started yet
            try:
                from . import raster_compiled       # numba missing, or nowhere to cache: raised here
            except Exception as exc:
                _COMPILED[key] = None
                _warn_fallback(exc)
                return None
            state = _COMPILED[key] = _Compiling()
            threading.Thread(target=state.run, args=(raster_compiled, dtype, attributes),
                             name="clshade-raster-compile").start()
            wait = COMPILE_WAIT_S if COMPILE_WAIT_S is None or _in_numba_cache(raster_compiled) else 0.0
    if not isinstance(state, _Compiling):
        return state
    if not state.done.wait(wait):
        return None                             # still compiling: the numpy code this time
    with _COMPILED_LOCK:
        if _COMPILED.get(key) is state:
            _COMPILED[key] = state.module
            if state.module is None:
                _warn_fallback(state.error)
    return state.module


def _in_numba_cache(compiled) -> bool:
    """Whether numba's on-disk cache holds the scan kernel of this source (its
    index, which numba keeps per source file and function); False where numba
    keeps it otherwise (this reads numba's own record)."""
    try:
        return bool(compiled.scan_bands._cache._cache_file._load_index())
    except Exception:
        return False


def _warn_fallback(exc: Exception) -> None:
    fallback.warn_compiled_unusable("the compiled rasterizer", 'backend="numpy" (the same G-buffer)', exc,
                                    stacklevel=4)


def _warm_up(compiled, dtype, attributes: bool) -> None:
    """Compile (or load) the kernels for dtype planes: rasterize two
    triangles through the same calls as a frame, one of them clipped by the
    near plane (so that the clipping's kernels are ready too)."""
    geometry = SceneGeometry(vertices=np.array([[-0.5, -0.5, 0.0], [0.5, -0.5, 0.0], [0.0, 0.5, 0.0],
                                                [0.0, 0.5, -2.0]]),
                             vertex_normals=np.array([[0.0, 0.0, 1.0]] * 4),
                             faces=np.array([[0, 1, 2], [0, 1, 3]], np.int32),
                             face_material=np.zeros(2, np.int32), vertex_material=np.zeros(4, np.int32),
                             materials=())
    _rasterize_compiled(compiled, geometry, np.eye(4), 4, 4, dtype, 1, attributes, True, _arrays.ArrayPool(0))


def _read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of a: numba compiles a function once per argument type,
    and a read-only array is a type of its own.  A one-object scene's face
    materials are read-only (geometry._object_ids), a concatenated scene's
    and the warm-up's are not: passed as they come, the first frame after the
    warm-up compiled scan_bands again (about 5 s, in the frame) for the
    other type."""
    view = a.view()
    view.flags.writeable = False
    return view


def _rasterize_compiled(compiled, geometry: SceneGeometry, projection: np.ndarray, width: int, height: int,
                        dtype, threads: int | None, attributes: bool, barycentrics: bool,
                        arrays: _arrays.ArrayPool, material_ids: bool = True, depth: bool = True) -> GBuffer:
    """rasterize(..., backend="numba"): this module's clipping (the numpy
    code's own results), clshade.raster_compiled's kernels for the rest."""
    threads = _thread_count(threads)
    faces = np.ascontiguousarray(geometry.faces, dtype=np.int32)
    contiguous = lambda a, t=np.float64: np.ascontiguousarray(a, dtype=t)     # noqa: E731

    def clip_faces(clip, clipped):
        pieces_clip, pieces_bary, pieces_face = _clip_pieces(clip[faces[clipped]], clipped)
        return (tuple(contiguous(a) for a in _project(pieces_clip, width, height)),
                contiguous(pieces_face, np.int32), contiguous(pieces_bary))
    # every pixel is written by the kernels (the barycentric planes where covered only): no fill passes here
    empty = arrays.empty
    out = {"face_id": empty((height, width), np.int32),
           "material_id": empty((height, width), np.int32) if material_ids else None,
           "depth": empty((height, width), np.float32) if depth else None,
           "bary": empty((3, height, width), dtype) if barycentrics else None,
           "position": empty((3, height, width), dtype) if attributes else None,
           "normal": empty((3, height, width), dtype) if attributes else None}
    vertex_attributes = (contiguous(geometry.vertices, dtype), contiguous(geometry.vertex_normals, dtype)) \
        if attributes else None
    with _pool(threads) as pool:
        compiled.scan(contiguous(geometry.vertices), contiguous(projection), faces,
                      None if geometry.hidden_faces is None else contiguous(geometry.hidden_faces, bool),
                      _read_only(contiguous(geometry.face_material, np.int32)), width, height, clip_faces, out,
                      vertex_attributes, lambda fn, items: _map(pool, fn, items), 1 if pool is None else threads)
    later_bary = None if barycentrics else \
        (lambda: rasterize(geometry, projection, width, height, dtype, threads, attributes=False,
                           material_ids=False, depth=False).bary_planes)
    gb = GBuffer(face_id=out["face_id"], material_id=out["material_id"], depth=out["depth"],
                 face_material=None if material_ids else contiguous(geometry.face_material, np.int32),
                 position_planes=out["position"], normal_planes=out["normal"], bary_planes=out["bary"],
                 dtype=dtype, barycentrics=later_bary,
                 interpolate=None if attributes else _LaterAttributes(geometry, threads), rasterizer="numba",
                 bary_background_unset=barycentrics,
                 later_depth=None if depth else _later_depth(geometry, projection, width, height, threads, "numba"))
    if not attributes:
        gb._interpolate.gbuffer = weakref.ref(gb)
    return gb
