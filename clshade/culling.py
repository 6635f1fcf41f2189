"""Conservative visibility tests for lights: what a light can provably not reach.

All tests work in eye space on bounding spheres and boxes, and only ever say
"cannot reach" when that is certain (they may keep a light that in the end
lights nothing, never drop one that lights something).

The per-tile light lists of tiled frames (tile_boxes, tile_light_lists)
run compiled by default (clshade.tiles_compiled: the same lists, entry for
entry); backend="numpy" runs the numpy code here, the reference.
"""
from __future__ import annotations

import numpy as np

from . import tiles_compiled
from .abi import LIGHT
from .errors import ValidationError

#: the per-tile light lists' implementations: "numba" (compiled, where numba
#: works; else numpy) and "numpy" (this module's reference code)
BACKENDS = ("numba", "numpy")

TILE_SIZE = 16          # pixels per side of a shading tile (tiled deferred shading)


#: (8, 3) which corners of a box take the high end of each axis: x slowest, z fastest
_CORNER_IS_HIGH = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], bool)


def object_spheres(scene) -> np.ndarray:
    """(n_objects, 4) float64 eye-space bounding spheres (cx, cy, cz, radius):
    the spheres around each mesh's transformed bounding box."""
    return bounding_spheres(scene.objects, scene.camera.view)


def bounding_spheres(objects, view: np.ndarray) -> np.ndarray:
    """(n_objects, 4) float64 bounding spheres (cx, cy, cz, radius) around each
    object's mesh bounding box moved by view @ model ((4, 4) view: the camera's
    for eye space, the identity for world space)."""
    out = np.zeros((len(objects), 4))
    for i, obj in enumerate(objects):
        lo, hi = obj.mesh.bounds
        corners = np.ones((8, 4))
        np.copyto(corners[:, :3], np.where(_CORNER_IS_HIGH, hi, lo))
        eye = corners @ (view @ obj.model).T
        centre = eye[:, :3].mean(axis=0)
        out[i, :3] = centre
        out[i, 3] = np.max(np.linalg.norm(eye[:, :3] - centre, axis=1))
    return out


def camera_frustum(camera, aspect: float) -> np.ndarray:
    """(6, 4) eye-space planes (a, b, c, d) of camera's view volume for an
    image of width / height aspect, unit normals, inside where
    a x + b y + c z + d >= 0: left, right, bottom, top, near, far.

    Made from the camera's own numbers, not extracted from its projection
    matrix: at a far/near ratio of 1e16 or more the matrix's z row rounds to
    (0, 0, -1, -2 near), which has lost the far plane (and the extraction
    then divides by zero, or turns the far plane round and culls everything)."""
    near, far = float(camera.near), float(camera.far)
    planes = np.zeros((6, 4))
    if camera.projection == "perspective":
        t = np.tan(np.radians(camera.fov_y) / 2.0)          # half-height per unit of depth
        s = t * aspect
        planes[0] = (1.0, 0.0, -s, 0.0)
        planes[1] = (-1.0, 0.0, -s, 0.0)
        planes[2] = (0.0, 1.0, -t, 0.0)
        planes[3] = (0.0, -1.0, -t, 0.0)
    else:
        hh = camera.height / 2.0
        hw = hh * aspect
        planes[0] = (1.0, 0.0, 0.0, hw)
        planes[1] = (-1.0, 0.0, 0.0, hw)
        planes[2] = (0.0, 1.0, 0.0, hh)
        planes[3] = (0.0, -1.0, 0.0, hh)
    planes[4] = (0.0, 0.0, -1.0, -near)
    planes[5] = (0.0, 0.0, 1.0, far)
    return planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)


def spheres_in_frustum(spheres: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(n,) bool: sphere (cx, cy, cz, r) is at least partly inside every plane
    (within a relative 1e-9 of its size and distance: rounding never culls)."""
    dist = spheres[:, :3] @ planes[:, :3].T + planes[:, 3]
    slack = 1e-9 * (np.linalg.norm(spheres[:, :3], axis=1) + spheres[:, 3] + np.max(np.abs(planes[:, 3])))
    return np.all(dist >= -(spheres[:, 3] + slack)[:, None], axis=1)


def cone_reaches_spheres(apex, axis, cos_cutoff: float, spheres: np.ndarray) -> np.ndarray:
    """(n,) bool: a spot cone (apex (3,), unit axis (3,), cos of its half-angle as
    SpotLight.cos_cutoff gives it: 0 for 90 degrees, -2 for no cone) can touch
    each sphere (cx, cy, cz, r) of spheres (n, 4)."""
    n = len(spheres)
    if cos_cutoff < -1.0:
        return np.ones(n, bool)
    return _cone_hits_spheres(np.broadcast_to(apex, (n, 3)), np.broadcast_to(axis, (n, 3)),
                              np.full(n, cos_cutoff), spheres[:, :3], spheres[:, 3])


def _compiled(backend: str):
    """tiles_compiled's kernels for backend "numba" (None where numba cannot be
    used), None for "numpy"."""
    if backend not in BACKENDS:
        raise ValidationError(f"backend: expected one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
    return tiles_compiled.kernels() if backend == "numba" else None


def tile_boxes(position_planes: np.ndarray, covered: np.ndarray, tile: int = TILE_SIZE, backend: str = "numba"):
    """Eye-space bounding boxes of the covered pixels of every screen tile.

    position_planes: (3, H, W) float32 or float64; covered: (H, W) bool.
    Returns (tiles_x, tiles_y, lo (T, 3), hi (T, 3) float64, any (T,) bool),
    T = tiles_x * tiles_y in row-major tile order; empty tiles have any =
    False (and lo +inf, hi -inf).  backend: "numba" or "numpy", the same
    boxes."""
    _, h, w = position_planes.shape
    tx, ty = -(-w // tile), -(-h // tile)
    compiled = _compiled(backend)
    if compiled is not None and position_planes.dtype in (np.float32, np.float64):
        lo, hi = np.empty((ty * tx, 3)), np.empty((ty * tx, 3))
        used = np.empty(ty * tx, bool)
        compiled.tile_boxes(np.ascontiguousarray(position_planes), np.ascontiguousarray(covered, bool), tile,
                            np.zeros(1, position_planes.dtype), lo, hi, used)
        return tx, ty, lo, hi, used
    any_covered = _tile_reduce(covered, np.logical_or, tile).reshape(-1)
    # uncovered pixels must not count: +inf for the minimum, -inf for the maximum
    # (adding 0 leaves a covered pixel's value exact)
    hide = np.full((h, w), np.inf, dtype=position_planes.dtype)
    hide[covered] = 0
    lo = np.empty((3, ty * tx))
    hi = np.empty((3, ty * tx))
    for c in range(3):
        lo[c] = _tile_reduce(position_planes[c] + hide, np.minimum, tile).reshape(-1)
        hi[c] = _tile_reduce(position_planes[c] - hide, np.maximum, tile).reshape(-1)
    return tx, ty, lo.T, hi.T, any_covered


def tile_boxes_interpolated(face_id: np.ndarray, bary_planes: np.ndarray, faces: np.ndarray, vertices: np.ndarray,
                            tile: int = TILE_SIZE, threads: int | None = None):
    """tile_boxes of the position planes a G-buffer would interpolate (the
    same boxes), from face_id (H, W) int32, bary_planes (3, H, W) float32
    or float64, faces (F, 3) and eye-space vertices (V, 3), without making
    the planes; None where numba cannot be used (the caller then takes the
    G-buffer's position planes).  threads: as for clshade.raster.rasterize
    (None: raster_threads()); the tile rows are split between them."""
    from . import raster             # the rasterizer's thread pool and thread count
    compiled = _compiled("numba")
    if compiled is None or bary_planes.dtype not in (np.float32, np.float64) or not faces.shape[0]:
        return None
    h, w = face_id.shape
    tx, ty = -(-w // tile), -(-h // tile)
    lo, hi = np.empty((ty * tx, 3)), np.empty((ty * tx, 3))
    used = np.empty(ty * tx, bool)
    args = (np.ascontiguousarray(face_id, np.int32), np.ascontiguousarray(bary_planes),
            np.ascontiguousarray(faces, np.int32), np.ascontiguousarray(vertices, bary_planes.dtype), tile, lo, hi, used)
    n = raster._thread_count(threads)
    step = -(-ty // n)
    rows = [(k, min(k + step, ty)) for k in range(0, ty, step)]
    with raster._pool(n, len(rows)) as pool:
        raster._map(pool, lambda r: compiled.tile_boxes_interpolated(*args, *r), rows)
    return tx, ty, lo, hi, used


def _tile_reduce(values: np.ndarray, ufunc, tile: int) -> np.ndarray:
    """(ceil(H / tile), ceil(W / tile)) reduction by ufunc of each tile of an
    (H, W) image; the last row and column of tiles may be partial."""
    def along(a, axis):
        n = a.shape[axis]
        full = n // tile
        head = np.take(a, np.arange(full * tile), axis=axis) if axis else a[:full * tile]
        shape = a.shape[:axis] + (full, tile) + a.shape[axis + 1:]
        parts = [ufunc.reduce(head.reshape(shape), axis=axis + 1)]
        if n % tile:
            tail = a[..., full * tile:] if axis else a[full * tile:]
            parts.append(ufunc.reduce(tail, axis=axis, keepdims=True))
        return np.concatenate(parts, axis=axis)
    return along(along(values, 0), 1)


def _sphere_hits_box(centre, radius, lo, hi):
    """Elementwise: sphere (centre (..., 3), radius (...)) reaches box [lo, hi] (..., 3)."""
    gap = np.maximum(lo - centre, 0.0) + np.maximum(centre - hi, 0.0)
    return np.sum(gap * gap, axis=-1) <= (radius * (1 + 1e-6)) ** 2


def _cone_hits_spheres(apex, axis, cos_cut, centre, radius):
    """Whether each cone reaches each sphere, pairwise: apex, axis, centre (n, 3); cos_cut, radius (n,).

    A cone of 90 degrees or more (cos_cut <= 0) is a half-space: the apex plane
    decides.  Otherwise the sphere must come within the half-angle (widened to
    match the kernel's SPOT_EDGE_EPS) of the axis."""
    v = centre - apex
    dist = np.linalg.norm(v, axis=1)
    safe = np.where(dist > 0, dist, 1.0)
    angle = np.arccos(np.clip(np.sum(v * axis, axis=1) / safe, -1.0, 1.0))
    half = np.arcsin(np.clip(radius / safe, 0.0, 1.0))
    reach = np.arccos(np.clip(cos_cut - 2e-6, -1.0, 1.0)) + 1e-6     # the kernel's SPOT_EDGE_EPS, widened
    half_space = cos_cut <= 0                                       # 90 degrees: the apex plane decides
    in_half = np.sum(v * axis, axis=1) >= -radius - 1e-9
    return (dist <= radius) | np.where(half_space, in_half, angle - half <= reach)


SUPER = 8               # tiles per side of a super-tile: lights are tested against these first


def tile_light_lists(position_planes: np.ndarray | None, covered: np.ndarray | None, lights: np.ndarray,
                     tile: int = TILE_SIZE, cone_only=None, backend: str = "numba", boxes=None):
    """Per screen tile, the range-limited lights that can reach a covered pixel of it.

    lights: (n, LIGHT.stride) packed eye-space light records (clshade.abi.LIGHT)
    that all have a range.  cone_only: (n,) bool, spotlights whose
    whole contribution lies inside their cone (no ambient), which may also be
    culled by the cone; None means none may.  Two levels: each light is tested
    against super-tiles of SUPER x SUPER tiles, then against the tiles of the
    super-tiles it reaches.  Returns (tiles_x, offsets (T + 1,) int32, ids (M,)
    int32): tile t's lights are ids[offsets[t]:offsets[t + 1]], ascending.
    backend: "numba" or "numpy", the same lists.  boxes: tile_boxes' result
    made already (tile_boxes_interpolated), or None: made here from
    position_planes (3, H, W) and covered (H, W) bool."""
    compiled = _compiled(backend)
    tx, ty, lo, hi, used = boxes if boxes is not None else tile_boxes(position_planes, covered, tile, backend)
    n_tiles = tx * ty
    offsets = np.zeros(n_tiles + 1, np.int32)
    if not lights.shape[0] or not used.any():
        return tx, offsets, np.zeros(0, np.int32)
    centre, radius = lights[:, LIGHT["position"]:LIGHT["position"] + 3], lights[:, LIGHT["range"]]
    coned = (lights[:, LIGHT["is_spot"]] != 0) & (np.zeros(len(lights), bool) if cone_only is None
                                    else np.asarray(cone_only, bool))
    # super-tile boxes: the union of their tiles' boxes (empty tiles hold +inf / -inf)
    sx = -(-tx // SUPER)
    s_lo = np.stack([_tile_reduce(lo[:, c].reshape(ty, tx), np.minimum, SUPER).reshape(-1) for c in range(3)], axis=1)
    s_hi = np.stack([_tile_reduce(hi[:, c].reshape(ty, tx), np.maximum, SUPER).reshape(-1) for c in range(3)], axis=1)
    if compiled is not None:
        t_idx, light = _compiled_pairs(compiled, lo, hi, used, tx, ty, s_lo, s_hi, sx, centre, radius)
        return tx, *_cone_filtered(t_idx, light, coned, lo, hi, centre, lights, n_tiles, offsets, ordered=True)
    s_used = np.isfinite(s_lo[:, 0])
    supers = np.flatnonzero(s_used)
    hit = _sphere_hits_box(centre[None], radius[None], s_lo[supers, None], s_hi[supers, None])   # (S, n)
    s_idx, l_idx = np.nonzero(hit)                  # grouped by super-tile
    bounds = np.searchsorted(s_idx, np.arange(supers.size + 1))
    oy, ox = np.divmod(np.arange(SUPER * SUPER), SUPER)
    tile_parts, light_parts = [np.zeros(0, np.intp)], [np.zeros(0, np.intp)]
    for j, sup in enumerate(supers):
        reached = l_idx[bounds[j]:bounds[j + 1]]
        if not reached.size:
            continue
        # the used tiles of this super-tile against the lights that reach it, (tiles, lights) at once
        sy_i, sx_i = divmod(int(sup), sx)
        ty_i, tx_i = sy_i * SUPER + oy, sx_i * SUPER + ox
        tiles = (ty_i * tx + tx_i)[(ty_i < ty) & (tx_i < tx)]
        tiles = tiles[used[tiles]]
        hits = _sphere_hits_box(centre[reached][None], radius[reached][None], lo[tiles][:, None], hi[tiles][:, None])
        ti, li = np.nonzero(hits)
        tile_parts.append(tiles[ti])
        light_parts.append(reached[li])
    t_idx, light = np.concatenate(tile_parts), np.concatenate(light_parts)
    return tx, *_cone_filtered(t_idx, light, coned, lo, hi, centre, lights, n_tiles, offsets, ordered=False)


def _compiled_pairs(compiled, lo, hi, used, tx, ty, s_lo, s_hi, sx, centre, radius) -> tuple:
    """(tile (M,), light (M,)) int64 pairs in (tile, light) order: the
    compiled tests, a counting pass then a filling one."""
    args = (np.ascontiguousarray(lo), np.ascontiguousarray(hi), used, tx, ty, np.ascontiguousarray(s_lo),
            np.ascontiguousarray(s_hi), sx, SUPER, np.ascontiguousarray(centre), (radius * (1 + 1e-6)) ** 2)
    counts = np.zeros(lo.shape[0], np.int64)
    none = np.zeros(0, np.int64)
    compiled.light_lists(*args, counts, none, none, False)
    t_idx, light = np.empty(int(counts.sum()), np.int64), np.empty(int(counts.sum()), np.int64)
    compiled.light_lists(*args, counts, t_idx, light, True)
    return t_idx, light


def _cone_filtered(t_idx, light, coned, lo, hi, centre, lights, n_tiles, offsets, ordered: bool) -> tuple:
    """(offsets, ids) of the (tile, light) pairs left after the spot cones'
    test, sorted by tile then light (ordered: they already are)."""
    spot = coned[light]
    if spot.any():
        # spot cones against the tile box's bounding sphere
        k, t = light[spot], t_idx[spot]
        box_c = (lo[t] + hi[t]) / 2
        box_r = np.linalg.norm(hi[t] - lo[t], axis=1) / 2
        ok = np.ones(len(light), bool)
        ok[spot] = _cone_hits_spheres(centre[k], lights[k, LIGHT.slice("direction")], lights[k, LIGHT["cos_cutoff"]],
                                     box_c, box_r)
        t_idx, light = t_idx[ok], light[ok]
    if not ordered:
        order = np.lexsort((light, t_idx))
        t_idx, light = t_idx[order], light[order]
    np.cumsum(np.bincount(t_idx, minlength=n_tiles), out=offsets[1:])
    return offsets, light.astype(np.int32)
