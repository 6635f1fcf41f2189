"""Host rasterizer: eye-space triangles to a G-buffer, vectorised numpy.

Conventions (OpenGL's):
- pixel (x, y) has its centre at (x + 0.5, y + 0.5); row 0 is the top row;
- screen positions are snapped to 1/256 pixel and edge functions are
  evaluated exactly in int64, with the top-left fill rule, so two triangles
  sharing an edge cover each pixel along it exactly once (no cracks, no double
  coverage);
- triangles are clipped against the near plane (and, only when they reach far
  outside the screen, against a guard band) before projection; the far plane
  and the depth range are applied per fragment;
- barycentrics are perspective-correct and always refer to the original
  mesh face, also for clipped pieces;
- depth is window depth in [0, 1] (float32); ties are broken towards the lower
  face id, so equal input gives a bitwise identical G-buffer.
There is no back-face culling: both sides of a triangle are rasterized.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .clip import clip_triangles
from .geometry import SceneGeometry

SUBPIXEL = 256          # fixed-point steps per pixel (8 sub-pixel bits, as GPUs use)
GUARD_BAND = 8.0        # NDC extent kept unclipped; beyond it triangles are clipped
CHUNK_CANDIDATES = 1 << 21   # candidate pixels (and winners) per vectorised batch: bounds the temporaries
EMPTY = -1              # face id / material id of a pixel no triangle covers


@dataclass(frozen=True)
class GBuffer:
    """Per-pixel surface data of one frame.

    face_id: (H, W) int32 index into the scene's concatenated faces, -1 = empty.
    material_id: (H, W) int32 object/material index, -1 = empty.
    depth: (H, W) float32 window depth in [0, 1]; 1 where empty.
    position_planes, normal_planes, bary_planes: (3, H, W) float32 (float64 for
    double precision) planes: eye-space position, interpolated (unnormalised)
    eye-space normal, perspective-correct barycentrics of the original face.
    Zero where empty.  The same data as (H, W, 3) views: position, normal,
    barycentric.
    """
    face_id: np.ndarray
    material_id: np.ndarray
    depth: np.ndarray
    position_planes: np.ndarray
    normal_planes: np.ndarray
    bary_planes: np.ndarray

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


def _frustum_reject(c: np.ndarray) -> np.ndarray:
    """(T,) bool: all three corners outside the same side of the view volume."""
    x, y, z, w = c[..., 0], c[..., 1], c[..., 2], c[..., 3]
    out = np.zeros(c.shape[0], dtype=bool)
    for side in (x > w, x < -w, y > w, y < -w, z > w, z < -w):
        out |= side.all(axis=1)
    return out


def _clip_stage(clip: np.ndarray):
    """Split triangles into ones that can be projected as they are and clipped pieces.

    clip: (F, 3, 4) float64 clip-space corners of every face.
    Returns (simple_ids, pieces_clip, pieces_bary, pieces_face)."""
    face = np.arange(clip.shape[0], dtype=np.int32)
    keep = ~_frustum_reject(clip)
    x, y, z, w = (clip[..., i] for i in range(4))
    limit = GUARD_BAND * w
    needs_clip = ((z < -w) | (np.abs(x) > limit) | (np.abs(y) > limit)).any(axis=1) & keep
    simple = np.flatnonzero(keep & ~needs_clip).astype(np.int32)
    sel = np.flatnonzero(needs_clip)
    c = clip[sel]
    b = np.broadcast_to(np.eye(3), (sel.size, 3, 3)).copy()
    f = face[sel]
    planes = ((0, 0, 1, 1),                      # near: z >= -w
              (-1, 0, 0, GUARD_BAND), (1, 0, 0, GUARD_BAND),
              (0, -1, 0, GUARD_BAND), (0, 1, 0, GUARD_BAND))
    for plane in planes:
        if c.shape[0] == 0:
            break
        c, b, f = clip_triangles(c, b, f, np.asarray(plane, dtype=np.float64))
    return simple, c, b, f


@dataclass
class _RasterTriangles:
    """Screen-space setup of the triangles to scan, after clipping."""
    face: np.ndarray        # (T,) int32 original face id
    bary_map: np.ndarray    # (T - n_simple, 3, 3) corner barycentrics of clipped pieces
    n_simple: int           # triangles [0, n_simple) map corners to face corners directly
    inv_w: np.ndarray       # (T, 3) float64 1 / w per corner (perspective correction)
    z_ndc: np.ndarray       # (T, 3) float64
    area: np.ndarray        # (T,) int64 twice the signed area, made positive
    edge_c: np.ndarray      # (T, 3) int64: E_i(p) = edge_c + edge_dx * py - edge_dy * px
    edge_dx: np.ndarray     # (T, 3) int64
    edge_dy: np.ndarray     # (T, 3) int64
    bias: np.ndarray        # (T, 3) int64: covered iff E_i >= bias_i (top-left rule)
    x0: np.ndarray          # (T,) int64 pixel bounding box, inclusive
    y0: np.ndarray
    bw: np.ndarray          # (T,) int64 box width and height in pixels
    bh: np.ndarray


def _setup(clip: np.ndarray, face: np.ndarray, bary_map: np.ndarray, n_simple: int,
           width: int, height: int) -> _RasterTriangles:
    w = clip[..., 3]
    inv_w = 1.0 / w
    ndc = clip[..., :3] * inv_w[..., None]
    sx = (ndc[..., 0] + 1.0) * (0.5 * width)
    sy = (1.0 - ndc[..., 1]) * (0.5 * height)
    X = np.rint(sx * SUBPIXEL).astype(np.int64)
    Y = np.rint(sy * SUBPIXEL).astype(np.int64)

    # Edge i is opposite corner i: edge 0 = 1->2, edge 1 = 2->0, edge 2 = 0->1.
    a = np.array([1, 2, 0])
    b = np.array([2, 0, 1])
    dx = X[:, b] - X[:, a]
    dy = Y[:, b] - Y[:, a]
    area = dx[:, 2] * (Y[:, 2] - Y[:, 0]) - dy[:, 2] * (X[:, 2] - X[:, 0])
    # Zero-area triangles cover no pixel centre: reject them explicitly.
    ok = area != 0
    sign = np.where(area > 0, 1, -1)[:, None]
    dx, dy = dx * sign, dy * sign           # orient every triangle so its inside is E > 0
    edge_c = dy * X[:, a] - dx * Y[:, a]
    # Top-left rule (y down): a top edge is horizontal going +x, a left edge goes up (-y).
    top_left = (dy < 0) | ((dy == 0) & (dx > 0))
    bias = np.where(top_left, 0, 1).astype(np.int64)

    half = SUBPIXEL // 2
    x0 = np.maximum(-((half - X.min(axis=1)) // SUBPIXEL), 0)
    x1 = np.minimum((X.max(axis=1) - half) // SUBPIXEL, width - 1)
    y0 = np.maximum(-((half - Y.min(axis=1)) // SUBPIXEL), 0)
    y1 = np.minimum((Y.max(axis=1) - half) // SUBPIXEL, height - 1)
    bw = np.maximum(x1 - x0 + 1, 0)
    bh = np.maximum(y1 - y0 + 1, 0)
    # A triangle whose box holds no pixel centre is too small to cover one.
    ok &= (bw > 0) & (bh > 0)

    idx = np.flatnonzero(ok)
    n_simple_kept = int(np.searchsorted(idx, n_simple))
    clipped_idx = idx[n_simple_kept:] - n_simple
    return _RasterTriangles(
        face=face[idx], bary_map=bary_map[clipped_idx], n_simple=n_simple_kept,
        inv_w=inv_w[idx], z_ndc=ndc[idx, :, 2], area=np.abs(area[idx]),
        edge_c=edge_c[idx], edge_dx=dx[idx], edge_dy=dy[idx], bias=bias[idx],
        x0=x0[idx], y0=y0[idx], bw=bw[idx], bh=bh[idx])


def _edge_values(t: _RasterTriangles, tri: np.ndarray, px: np.ndarray, py: np.ndarray):
    """(3, n) int64 edge functions of pixel centres (px, py) (fixed point) in triangles tri."""
    return (t.edge_c[tri] + t.edge_dx[tri] * py[:, None] - t.edge_dy[tri] * px[:, None]).T


def _fragments(t: _RasterTriangles, width: int):
    """Covered pixels of every triangle: (pixel index, depth-and-face key, triangle).

    Candidates are the pixels of each triangle's bounding box, batched; a
    batch holds whole triangles, contiguous, so per-triangle values reach
    their candidates by np.repeat (sequential) rather than by fancy indexing.
    The edge functions and the depth are affine in the pixel: each is its
    value at the box's first pixel centre plus integer steps per column and
    row (exact in int64 for the edge functions)."""
    counts = t.bw * t.bh
    ends = np.cumsum(counts)
    half = SUBPIXEL // 2
    # per triangle: edge functions (minus the fill-rule bias) at the box origin, steps per pixel
    ox = t.x0 * SUBPIXEL + half
    oy = t.y0 * SUBPIXEL + half
    e0 = t.edge_c + t.edge_dx * oy[:, None] - t.edge_dy * ox[:, None] - t.bias       # (T, 3) int64
    step_x = -t.edge_dy * SUBPIXEL
    step_y = t.edge_dx * SUBPIXEL
    # window-space depth plane: z = sum_i E_i z_i / A
    inv_area = 1.0 / t.area
    z0 = np.einsum("ti,ti->t", (e0 + t.bias).astype(np.float64), t.z_ndc) * inv_area
    zx = np.einsum("ti,ti->t", step_x.astype(np.float64), t.z_ndc) * inv_area
    zy = np.einsum("ti,ti->t", step_y.astype(np.float64), t.z_ndc) * inv_area
    pix_parts, key_parts, tri_parts = [], [], []
    start_tri = 0
    n = counts.size
    while start_tri < n:
        base = ends[start_tri] - counts[start_tri]
        stop_tri = max(int(np.searchsorted(ends, base + CHUNK_CANDIDATES, side="right")), start_tri + 1)
        sl = slice(start_tri, stop_tri)
        cnt = counts[sl]
        rep = lambda values: np.repeat(values[sl], cnt, axis=0)       # noqa: E731 - per-triangle to per-candidate
        local = np.arange(int(cnt.sum()), dtype=np.int64) - rep(ends - counts - base)
        bw = rep(t.bw)
        ly = local // bw
        lx = local - ly * bw
        inside = None
        for i in range(3):
            e = np.repeat(e0[sl, i], cnt) + np.repeat(step_x[sl, i], cnt) * lx + np.repeat(step_y[sl, i], cnt) * ly
            inside = e >= 0 if inside is None else inside & (e >= 0)
        tri = np.repeat(np.arange(start_tri, stop_tri, dtype=np.int32), cnt)[inside]
        lx, ly = lx[inside], ly[inside]
        z = z0[tri] + zx[tri] * lx + zy[tri] * ly
        in_depth = (z >= -1.0) & (z <= 1.0)
        depth = ((z[in_depth] + 1.0) * 0.5).astype(np.float32)
        tri, lx, ly = tri[in_depth], lx[in_depth], ly[in_depth]
        # Positive float32 bit patterns sort like the floats: the key orders by
        # depth first, then by face id, so ties resolve deterministically.
        key = (depth.view(np.uint32).astype(np.uint64) << np.uint64(32)) | t.face[tri].astype(np.uint64)
        pix = (t.y0[tri] + ly) * width + (t.x0[tri] + lx)
        pix_parts.append(pix.astype(np.int32))      # int32: images stay below 2**31 pixels
        key_parts.append(key)
        tri_parts.append(tri)
        start_tri = stop_tri
    if not pix_parts:
        return np.zeros(0, np.int32), np.zeros(0, np.uint64), np.zeros(0, np.int32)
    return np.concatenate(pix_parts), np.concatenate(key_parts), np.concatenate(tri_parts)


def _scan(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int):
    """Clip, set up and scan all faces: (setup, pixel index, key, triangle) of every fragment."""
    verts_clip = np.concatenate([geometry.vertices, np.ones((geometry.n_vertices, 1))], axis=1) @ projection.T
    tri_clip = verts_clip[geometry.faces]                    # (F, 3, 4)
    simple, piece_clip, piece_bary, piece_face = _clip_stage(tri_clip)
    all_clip = np.concatenate([tri_clip[simple], piece_clip])
    all_face = np.concatenate([simple, piece_face]).astype(np.int32)
    del tri_clip, verts_clip
    t = _setup(all_clip, all_face, piece_bary, simple.size, width, height)
    del all_clip
    return (t, *_fragments(t, width))


def coverage_count(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int) -> np.ndarray:
    """(H, W) int32: how many triangles cover each pixel centre, before the depth
    test (a diagnostic: a closed mesh seen from outside gives an even count)."""
    _, pix, _, _ = _scan(geometry, projection, width, height)
    return np.bincount(pix, minlength=width * height).astype(np.int32).reshape(height, width)


def rasterize(geometry: SceneGeometry, projection: np.ndarray, width: int, height: int,
              dtype=np.float32) -> GBuffer:
    """Rasterize eye-space geometry into a G-buffer.

    geometry: the scene in eye space; projection: (4, 4) float64 eye-to-clip;
    width, height: image size in pixels; dtype: float type of the G-buffer planes.
    """
    n_pix = width * height
    t, pix, key, tri = _scan(geometry, projection, width, height)
    zbuf = np.full(n_pix, np.iinfo(np.uint64).max, dtype=np.uint64)
    np.minimum.at(zbuf, pix, key)
    won = key == zbuf[pix]
    pix, tri = pix[won], tri[won]

    face_id = np.full(n_pix, EMPTY, dtype=np.int32)
    material_id = np.full(n_pix, EMPTY, dtype=np.int32)
    depth = np.ones(n_pix, dtype=np.float32)
    depth[pix] = (zbuf[pix] >> np.uint64(32)).astype(np.uint32).view(np.float32)
    del zbuf, key
    planes = [np.zeros((3, n_pix), dtype=dtype) for _ in range(3)]    # position, normal, barycentric
    # Winners in batches: the float64 temporaries hold 9 values per pixel.
    for start in range(0, pix.size, CHUNK_CANDIDATES):
        p_w, t_w = pix[start:start + CHUNK_CANDIDATES], tri[start:start + CHUNK_CANDIDATES]
        # perspective-correct barycentrics, then mapped to the original face
        px = (p_w % width) * SUBPIXEL + SUBPIXEL // 2
        py = (p_w // width) * SUBPIXEL + SUBPIXEL // 2
        lam = (_edge_values(t, t_w, px, py) / t.area[t_w]).T         # (n, 3) screen-space
        q = lam * t.inv_w[t_w]
        bary = q / q.sum(axis=1, keepdims=True)
        clipped = t_w >= t.n_simple
        if np.any(clipped):
            bary[clipped] = np.einsum("ni,nij->nj", bary[clipped], t.bary_map[t_w[clipped] - t.n_simple])
        face = t.face[t_w]
        face_id[p_w] = face
        material_id[p_w] = geometry.face_material[face]
        corners = geometry.faces[face]                               # (n, 3)
        planes[0][:, p_w] = np.einsum("ni,nij->jn", bary, geometry.vertices[corners])
        planes[1][:, p_w] = np.einsum("ni,nij->jn", bary, geometry.vertex_normals[corners])
        planes[2][:, p_w] = bary.T
    planes = [plane.reshape(3, height, width) for plane in planes]
    return GBuffer(face_id=face_id.reshape(height, width), material_id=material_id.reshape(height, width),
                   depth=depth.reshape(height, width), position_planes=planes[0],
                   normal_planes=planes[1], bary_planes=planes[2])
