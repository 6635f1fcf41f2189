"""Conservative visibility tests for lights: what a light can provably not reach.

All tests work in eye space on bounding spheres and boxes, and only ever say
"cannot reach" when that is certain (they may keep a light that in the end
lights nothing, never drop one that lights something).
"""
from __future__ import annotations

import numpy as np

TILE_SIZE = 16          # pixels per side of a shading tile (tiled deferred shading)


def object_spheres(scene) -> np.ndarray:
    """(n_objects, 4) float64 eye-space bounding spheres (cx, cy, cz, radius):
    the spheres around each mesh's transformed bounding box."""
    view = scene.camera.view
    out = np.zeros((len(scene.objects), 4))
    for i, obj in enumerate(scene.objects):
        lo, hi = obj.mesh.vertices.min(axis=0), obj.mesh.vertices.max(axis=0)
        corners = np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
        eye = corners @ (view @ obj.model).T
        centre = eye[:, :3].mean(axis=0)
        out[i, :3] = centre
        out[i, 3] = np.max(np.linalg.norm(eye[:, :3] - centre, axis=1))
    return out


def frustum_planes(projection: np.ndarray) -> np.ndarray:
    """(6, 4) eye-space planes (a, b, c, d), normalised, inside where a x + b y + c z + d >= 0
    (Gribb and Hartmann's extraction from the projection matrix)."""
    p = projection
    planes = np.array([p[3] + p[0], p[3] - p[0], p[3] + p[1], p[3] - p[1], p[3] + p[2], p[3] - p[2]])
    return planes / np.linalg.norm(planes[:, :3], axis=1, keepdims=True)


def spheres_in_frustum(spheres: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """(n,) bool: sphere (cx, cy, cz, r) is at least partly inside every plane."""
    dist = spheres[:, :3] @ planes[:, :3].T + planes[:, 3]
    return np.all(dist >= -spheres[:, 3:4], axis=1)


def cone_reaches_spheres(apex, axis, cutoff_deg: float, spheres: np.ndarray) -> np.ndarray:
    """(n,) bool: a spot cone (apex (3,), unit axis (3,), half-angle) can touch each sphere."""
    if cutoff_deg >= 90.0:
        # a cone of 90 degrees or more is a half-space (or everything): keep it
        # unless the sphere lies wholly behind the apex plane
        if cutoff_deg == 180.0:
            return np.ones(len(spheres), bool)
        return (spheres[:, :3] - apex) @ axis >= -spheres[:, 3] - 1e-9
    v = spheres[:, :3] - apex
    dist = np.linalg.norm(v, axis=1)
    inside = dist <= spheres[:, 3]
    cos_a = np.clip((v @ axis) / np.where(dist > 0, dist, 1.0), -1.0, 1.0)
    angle = np.arccos(cos_a)
    half = np.arcsin(np.clip(spheres[:, 3] / np.where(dist > 0, dist, 1.0), 0.0, 1.0))
    # the kernel counts cos(phi) >= cos(cutoff) - 1e-6 as inside: widen the cone to match, plus rounding
    reach = np.arccos(np.clip(np.cos(np.radians(cutoff_deg)) - 2e-6, -1.0, 1.0)) + 1e-6
    return inside | (angle - half <= reach)


def tile_boxes(position_planes: np.ndarray, covered: np.ndarray, tile: int = TILE_SIZE):
    """Eye-space bounding boxes of the covered pixels of every screen tile.

    position_planes: (3, H, W); covered: (H, W) bool.  Returns (tiles_x,
    tiles_y, lo (T, 3), hi (T, 3), any (T,) bool), T = tiles_x * tiles_y in
    row-major tile order; empty tiles have any = False."""
    _, h, w = position_planes.shape
    tx, ty = -(-w // tile), -(-h // tile)
    pad = ((0, 0), (0, ty * tile - h), (0, tx * tile - w))
    pos = np.pad(position_planes.astype(np.float64, copy=False), pad)
    cov = np.pad(covered, pad[1:])
    pos = pos.reshape(3, ty, tile, tx, tile)
    cov = cov.reshape(ty, tile, tx, tile)
    lo = np.where(cov, pos, np.inf).min(axis=(2, 4)).reshape(3, -1).T
    hi = np.where(cov, pos, -np.inf).max(axis=(2, 4)).reshape(3, -1).T
    return tx, ty, lo, hi, cov.any(axis=(1, 3)).reshape(-1)


def tile_light_lists(position_planes: np.ndarray, covered: np.ndarray, lights: np.ndarray,
                     tile: int = TILE_SIZE, cone_only=None):
    """Per screen tile, the range-limited lights that can reach a covered pixel of it.

    lights: (n, 16) packed eye-space light records (lighting.h layout) that all
    have a range.  cone_only: (n,) bool, spotlights whose whole contribution
    lies inside their cone (no ambient), which may also be culled by the cone;
    None means none may.  Returns (tiles_x, offsets (T + 1,) int32, ids (M,) int32):
    tile t's lights are ids[offsets[t]:offsets[t + 1]], in ascending order."""
    tx, ty, lo, hi, used = tile_boxes(position_planes, covered, tile)
    n_tiles = tx * ty
    counts = np.zeros(n_tiles, np.int64)
    id_parts = []
    if lights.shape[0] and used.any():
        tiles = np.flatnonzero(used)
        centre = lights[:, 0:3]
        radius = lights[:, 13]
        box_lo, box_hi = lo[tiles], hi[tiles]
        box_c = (box_lo + box_hi) / 2
        box_r = np.linalg.norm(box_hi - box_lo, axis=1) / 2
        keep_rows, keep_cols = [], []
        step = max(1, (1 << 22) // max(1, len(tiles)))
        for start in range(0, lights.shape[0], step):
            sl = slice(start, start + step)
            # sphere (light range) against the tile's box: distance from the centre to the box
            gap = np.maximum(box_lo[:, None, :] - centre[None, sl, :], 0.0) + \
                np.maximum(centre[None, sl, :] - box_hi[:, None, :], 0.0)
            hit = np.sum(gap * gap, axis=2) <= (radius[None, sl] * (1 + 1e-6)) ** 2
            # spot cones against the box's bounding sphere
            spot = lights[sl, 12] != 0
            if cone_only is None:
                spot[:] = False
            else:
                spot &= np.asarray(cone_only, bool)[sl]
            if spot.any():
                for j in np.flatnonzero(spot):
                    k = start + j
                    cos_cut = lights[k, 7]
                    cutoff = 90.0 if cos_cut <= 0 else float(np.degrees(np.arccos(min(cos_cut, 1.0))))
                    spheres = np.column_stack([box_c, box_r])
                    hit[:, j] &= cone_reaches_spheres(centre[k], lights[k, 4:7], cutoff, spheres)
            r, c = np.nonzero(hit)
            keep_rows.append(tiles[r])
            keep_cols.append(c + start)
        rows = np.concatenate(keep_rows)
        cols = np.concatenate(keep_cols)
        order = np.lexsort((cols, rows))
        rows, cols = rows[order], cols[order]
        counts = np.bincount(rows, minlength=n_tiles)
        id_parts = [cols]
    offsets = np.zeros(n_tiles + 1, np.int32)
    np.cumsum(counts, out=offsets[1:])
    ids = np.concatenate(id_parts).astype(np.int32) if id_parts else np.zeros(0, np.int32)
    return tx, offsets, ids
