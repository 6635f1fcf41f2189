"""Suite shadows: what shadow maps cost in time and memory, and buy in accuracy.

Part A (the target, issue 18): a 520k-triangle sphere over a plane at
1920x1080, per-pixel Phong, one spot light: the frame without shadows
against the frame with a 2048² shadow map (pcf3), medians after a warm-up.
"shadowed" frames reuse their map (the light and geometry do not move);
"map" is the time to make the map alone (the host rasterizer, depth only).
Target: the shadowed frame at most 1.6x the unshadowed one.

Part B (the accuracy axis): map size 512 to 4096 against filter, on a
smaller scene (a 4k-triangle sphere over a plane, spot light): the
fraction of floor pixels whose lit/shadowed state differs from the exact
ray cast (clshade.reference.ray_visibility), away from the shadow's edge
(pixels whose 3x3 neighbours the ray cast agrees on), with frame time and
the map's memory.
"""
from __future__ import annotations

import numpy as np

import clshade
from clshade import reference, shapes
from clshade.geometry import eye_space_geometry
from clshade.shadows import ShadowCache
from clshade.transforms import translation

from .. import common

NAME = "shadows"
FLOOR = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.8, 0.8, 0.8), specular=(0, 0, 0))
AMBIENT = (0.2, 0.2, 0.2)
SIZES = (512, 1024, 2048, 4096)
FILTERS = ("none", "pcf3", "pcf5")


def sphere_over_plane(theta: int, phi: int, shadows: bool) -> clshade.Scene:
    """A sphere (theta x phi UV, 2 theta (phi - 1) triangles) over a 10 x 10 plane, one spot light."""
    spot = clshade.SpotLight((1, 6, 1), direction=(-0.15, -1, -0.15), cutoff=35, ambient=AMBIENT, shadows=shadows)
    return clshade.Scene([clshade.Object(_mesh(theta, phi), clshade.Material(shininess=40), translation((0, 1.5, 0))),
                          clshade.Object(_plane(), FLOOR)], [spot],
                         clshade.Camera.look_at(eye=(0, 5, 9), at=(0, 0.5, 0), up=(0, 1, 0)))


_MESHES: dict = {}


def _mesh(theta, phi):
    if (theta, phi) not in _MESHES:
        _MESHES[(theta, phi)] = shapes.sphere(1.0, theta, phi)
    return _MESHES[(theta, phi)]


def _plane():
    if "plane" not in _MESHES:
        _MESHES["plane"] = shapes.plane(10.0)
    return _MESHES["plane"]


def frame_costs(renderer, w: int, h: int, theta: int, phi: int, repeats: int, size: int = 2048) -> dict:
    """Part A: median seconds of the unshadowed and the shadowed frame (map
    reused) and of making the map, and their ratio."""
    plain = sphere_over_plane(theta, phi, False)
    lit = sphere_over_plane(theta, phi, True)
    # interleaved, so that a busy machine slows both alike
    plain_t, shadow_t = [], []
    for _ in range(repeats):
        plain_t += common.timed(lambda: renderer.render(plain, w, h), 1)[0]
        times, frame = common.timed(lambda: renderer.render(lit, w, h, shadow_map=size), 1)
        shadow_t += times

    def fresh():
        renderer.shadow_maps = ShadowCache()
        return renderer.render(lit, w, h, shadow_map=size)
    cold_t, _ = common.timed(fresh, max(1, repeats // 2))
    out = {"triangles": sum(o.mesh.n_faces for o in lit.objects), "size": [w, h], "map": size,
           "plain_frame_s": common.median(plain_t), "shadow_frame_s": common.median(shadow_t),
           "shadow_frame_new_map_s": common.median(cold_t), "shadows": frame.plan.feature("shadows").reason}
    out["map_s"] = out["shadow_frame_new_map_s"] - out["shadow_frame_s"]
    out["ratio"] = out["shadow_frame_s"] / out["plain_frame_s"]
    out["ratio_new_map"] = out["shadow_frame_new_map_s"] / out["plain_frame_s"]
    return out


def _interior(ref: np.ndarray) -> np.ndarray:
    h, w = ref.shape
    pad = np.pad(ref, 1, mode="edge")
    same = np.ones_like(ref)
    for dy in range(3):
        for dx in range(3):
            same &= pad[dy:dy + h, dx:dx + w] == ref
    return same


def accuracy(renderer, w: int, h: int, sizes=SIZES, filters=FILTERS, repeats: int = 2, bar=None) -> list:
    """Part B: one row per (map size, filter): misclassified floor pixels
    against the ray cast, frame time, map bytes."""
    plain = sphere_over_plane(64, 32, False)
    lit = sphere_over_plane(64, 32, True)
    base = renderer.render(plain, w, h)
    gb = base.gbuffer
    reach = (gb.material_id == 1) & (base.color[..., 0] - 0.02 > 1e-3)
    geom = eye_space_geometry(lit)
    light = reference._to_eye(lit.lights[0], lit.camera.view)
    ref = np.ones((h, w), bool)
    ref[reach] = reference.ray_visibility(gb.position.astype(np.float64)[reach], light, geom.vertices[geom.faces])
    interior = reach & _interior(ref)
    rows = []
    for size in sizes:
        for filt in filters:
            times, frame = common.timed(lambda: renderer.render(lit, w, h, shadow_map=size, shadow_filter=filt,
                                                                gbuffer=gb), repeats)
            cs, cu = frame.color[..., 0].astype(np.float64), base.color[..., 0].astype(np.float64)
            vis = np.ones((h, w))
            vis[reach] = (cs[reach] - 0.02) / (cu[reach] - 0.02)
            bad = interior & ((vis > 0.5) != ref)
            rows.append({"map": size, "filter": filt, "misclassified": float(bad.sum() / max(reach.sum(), 1)),
                         "misclassified_px": int(bad.sum()), "floor_px": int(reach.sum()),
                         "frame_s": common.median(times), "map_bytes": 4 * size * size})
            if bar is not None:
                bar.advance(f"{size}² {filt}")
    return rows


def run(ctx) -> dict:
    (w, h), (theta, phi), repeats = ((640, 360), (256, 128), 2) if ctx.quick else ((1920, 1080), (512, 512), 3)
    sizes = SIZES[:2] if ctx.quick else SIZES
    bar = ctx.bar(1 + len(sizes) * len(FILTERS), NAME)
    target = frame_costs(ctx.renderer, w, h, theta, phi, repeats)
    bar.advance("target frame")
    rows = accuracy(ctx.renderer, 320, 180, sizes, FILTERS, bar=bar)
    bar.close()
    return {"target": target, "rows": rows,
            "scene_note": f"Part A: {target['triangles']}-triangle sphere over a plane, {w}x{h}, Phong, one spot "
                          "(2048², pcf3). Part B: 4k-triangle sphere over a plane at 320x180, relit on one "
                          "G-buffer; misclassified: floor pixels whose lit/shadowed state differs from the "
                          "ray cast, away from the shadow's edge."}


if __name__ == "__main__":      # python -m bench.suites.shadows [--quick]: the numbers without the report
    import json
    import sys
    quick = "--quick" in sys.argv
    r = clshade.Renderer()
    size, mesh = ((640, 360), (256, 128)) if quick else ((1920, 1080), (512, 512))
    print(json.dumps(frame_costs(r, *size, *mesh, repeats=5), indent=1))
    if "--target" in sys.argv:
        sys.exit(0)
    for row in accuracy(r, 320, 180, SIZES[:2] if quick else SIZES, FILTERS):
        print(json.dumps(row))
