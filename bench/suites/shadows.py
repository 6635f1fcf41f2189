"""Suite shadows: what shadow maps cost in time and memory, and buy in accuracy.

Part A (the target, issue 18): a 520k-triangle sphere over a plane at
1920x1080, per-pixel Phong, one spot light: the frame without shadows
against the frame with a 2048² shadow map (pcf3), interleaved (plain,
map reused, map remade, plain, ...), medians of 7 after a warm-up.
"Map reused": the light and geometry do not move, so the map is kept;
"map remade": the light moves a little every frame (the geometry does
not), so every frame makes its map (the host rasterizer's depth-only
scan).  "map" is the mean time of making one map (ShadowCache.made_s;
on a thread of its own, while the frame rasterizes its G-buffer).
Target: the shadowed frame at most 1.6x the unshadowed one, the map
remade in the frame.

Part B (the accuracy axis): map size 512 to 4096 against filter, on a
scene where they differ: a grating of thin bars (0.015 world units
across, 1.2 above the floor) under a low directional light, seen close
up: the fraction of floor pixels whose lit/shadowed state differs from
the exact ray cast (clshade.reference.ray_visibility), away from the
shadow's edge (pixels whose 3x3 neighbours the ray cast agrees on), with
frame time and the map's memory.  A small map cannot hold bars thinner
than its texels (their shadows break up), and a wider filter's larger
depth bias lets light through thin casters.

Part C (the target's accuracy check): the sphere over a plane of Part A
(4k triangles) lit by the spot and by a point light (cube map), 2048²,
pcf3: misclassified floor pixels (target: at most 0.5 %), and acne: pixels
of a plane facing the light, nothing between (a box under it keeps it in
the map), that are not fully lit (target: none).
"""
from __future__ import annotations

import dataclasses

import numpy as np

import clshade
from clshade import reference, shapes
from clshade.geometry import eye_space_geometry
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
    """Part A: median seconds of the unshadowed frame, the shadowed frame
    with its map reused and with its map remade (the light moving), their
    ratios, and the map's share of the remade frame."""
    plain = sphere_over_plane(theta, phi, False)
    lit = sphere_over_plane(theta, phi, True)
    spot = lit.lights[0]

    def moved(k):       # the spot a little further along x: a new map, the same geometry
        light = dataclasses.replace(spot, position=(spot.position[0] + 0.002 * k, *spot.position[1:3]))
        return clshade.Scene(lit.objects, [light], lit.camera)
    for sc in (plain, lit, moved(-1)):              # warm-up: kernels built, geometry and scratch kept
        renderer.render(sc, w, h, shadow_map=size)
    made, made_s = renderer.shadow_maps.made, renderer.shadow_maps.made_s
    plain_t, reused_t, remade_t = [], [], []
    frame = None
    for k in range(repeats):        # interleaved, so that a busy machine slows all three alike
        plain_t += common.timed(lambda: renderer.render(plain, w, h), 1, warmup=0)[0]
        times, frame = common.timed(lambda: renderer.render(lit, w, h, shadow_map=size), 1, warmup=0)
        reused_t += times
        # k + 1: moved(0) is lit itself, whose map was just reused
        remade_t += common.timed(lambda: renderer.render(moved(k + 1), w, h, shadow_map=size), 1, warmup=0)[0]
    remade_maps = renderer.shadow_maps.made - made
    out = {"triangles": sum(o.mesh.n_faces for o in lit.objects), "size": [w, h], "map": size,
           "repeats": repeats, "maps_remade": remade_maps,
           "plain_frame_s": common.median(plain_t), "shadow_frame_s": common.median(reused_t),
           "shadow_frame_new_map_s": common.median(remade_t),
           "plain_spread": common.spread(plain_t), "reused_spread": common.spread(reused_t),
           "remade_spread": common.spread(remade_t),
           "shadows": frame.plan.feature("shadows").reason,
           "map_s": (renderer.shadow_maps.made_s - made_s) / max(remade_maps, 1)}
    out["ratio"] = out["shadow_frame_s"] / out["plain_frame_s"]
    out["ratio_new_map"] = out["shadow_frame_new_map_s"] / out["plain_frame_s"]
    # per repeat, each frame against the plain frame taken just before it
    out["ratio_pairs"] = common.median([b / a for a, b in zip(plain_t, reused_t)])
    out["ratio_new_map_pairs"] = common.median([b / a for a, b in zip(plain_t, remade_t)])
    return out


def _interior(ref: np.ndarray) -> np.ndarray:
    h, w = ref.shape
    pad = np.pad(ref, 1, mode="edge")
    same = np.ones_like(ref)
    for dy in range(3):
        for dx in range(3):
            same &= pad[dy:dy + h, dx:dx + w] == ref
    return same


GRATING_BAR = 0.015         # bars this wide: a 512² map's texel is about 0.03 here, a 4096²'s 0.004


def grating(shadows: bool, light=None) -> clshade.Scene:
    """Part B's scene: a floor (object 0) under a grating of 7 x 7 thin bars
    (boxes GRATING_BAR across, 170 triangles in all) 1.2 above it, a low
    directional light (36 degrees above the horizon), a camera close up."""
    bar, height, span, n = GRATING_BAR, 1.2, 2.4, 7
    objects = [clshade.Object(_plane(), FLOOR)]
    for x in np.linspace(-span / 2, span / 2, n):
        objects.append(_box((x, height, 0), (bar, bar, span + 0.2)))
        objects.append(_box((0, height + bar, x), (span + 0.2, bar, bar)))
    light = light or clshade.PointLight((0.5, 0.8, 1.0, 0), ambient=AMBIENT)
    return clshade.Scene(objects, [dataclasses.replace(light, shadows=shadows)],
                         clshade.Camera.look_at(eye=(0, 3.6, 3.4), at=(0, 0, -0.5), up=(0, 1, 0), fov_y=14))


def _box(centre, size) -> clshade.Object:
    if "cube" not in _MESHES:
        _MESHES["cube"] = shapes.cube(1.0)
    return clshade.Object(_MESHES["cube"], clshade.Material(diffuse=(0.7, 0.55, 0.1)),
                          translation(centre) @ np.diag([*size, 1.0]))


def _classified(renderer, plain, lit, floor: int, w: int, h: int):
    """(unshadowed frame, floor pixels the light reaches (H, W) bool, ray-cast
    visibility (H, W) bool, interior (H, W) bool) of a scene pair."""
    base = renderer.render(plain, w, h)
    gb = base.gbuffer
    reach = (gb.material_id == floor) & (base.color[..., 0] - 0.02 > 1e-3)
    geom = eye_space_geometry(lit)
    light = reference._to_eye(lit.lights[0], lit.camera.view)
    ref = np.ones((h, w), bool)
    ref[reach] = reference.ray_visibility(gb.position.astype(np.float64)[reach], light, geom.vertices[geom.faces])
    return base, reach, ref, reach & _interior(ref)


def _visibility(frame, base, reach) -> np.ndarray:
    """(H, W) float64: the shadowed frame's red over the unshadowed one's, less the floor's ambient."""
    cs, cu = frame.color[..., 0].astype(np.float64), base.color[..., 0].astype(np.float64)
    vis = np.ones(cs.shape)
    vis[reach] = (cs[reach] - 0.02) / (cu[reach] - 0.02)
    return vis


def accuracy(renderer, w: int, h: int, sizes=SIZES, filters=FILTERS, repeats: int = 2, bar=None) -> list:
    """Part B: one row per (map size, filter) on the grating: misclassified
    floor pixels against the ray cast, frame time, map bytes."""
    plain, lit = grating(False), grating(True)
    base, reach, ref, interior = _classified(renderer, plain, lit, 0, w, h)
    rows = []
    for size in sizes:
        for filt in filters:
            times, frame = common.timed(lambda: renderer.render(lit, w, h, shadow_map=size, shadow_filter=filt,
                                                                gbuffer=base.gbuffer), repeats)
            vis = _visibility(frame, base, reach)
            bad = interior & ((vis > 0.5) != ref)
            rows.append({"map": size, "filter": filt, "misclassified": float(bad.sum() / max(reach.sum(), 1)),
                         "misclassified_px": int(bad.sum()), "floor_px": int(reach.sum()),
                         "leaks_px": int((bad & ~ref).sum()), "shadowed_px": int((reach & ~ref).sum()),
                         "frame_s": common.median(times), "map_bytes": 4 * size * size})
            if bar is not None:
                bar.advance(f"{size}² {filt}")
    return rows


def target_check(renderer, w: int, h: int, size: int = 2048, filt: str = "pcf3") -> list:
    """Part C: the sphere over a plane (4k triangles) under the spot and
    under a point light: misclassified floor pixels; and acne pixels of a lit
    plane (with a box under it, so that the plane is in the map)."""
    rows = []
    point = clshade.PointLight((1.5, 5, 0.5), ambient=AMBIENT)
    for name, light in (("spot", None), ("point (cube map)", point)):
        plain, lit = sphere_over_plane(64, 32, False), sphere_over_plane(64, 32, True)
        if light is not None:
            plain, lit = (clshade.Scene(sc.objects, [dataclasses.replace(light, shadows=on)], sc.camera)
                          for sc, on in ((plain, False), (lit, True)))
        base, reach, ref, interior = _classified(renderer, plain, lit, 1, w, h)
        frame = renderer.render(lit, w, h, shadow_map=size, shadow_filter=filt, gbuffer=base.gbuffer)
        bad = interior & ((_visibility(frame, base, reach) > 0.5) != ref)
        rows.append({"scene": f"sphere over a plane, {name}", "map": size, "filter": filt,
                     "misclassified": float(bad.sum() / max(reach.sum(), 1)), "misclassified_px": int(bad.sum()),
                     "floor_px": int(reach.sum()), "shadowed_px": int((reach & ~ref).sum())})
    objects = [clshade.Object(_plane(), FLOOR), _box((0, -2, 0), (1, 1, 1))]
    spot = sphere_over_plane(8, 4, True).lights[0]
    cam = sphere_over_plane(8, 4, True).camera
    plain = clshade.Scene(objects, [dataclasses.replace(spot, shadows=False)], cam)
    lit = clshade.Scene(objects, [spot], cam)
    fu = renderer.render(plain, w, h)
    fs = renderer.render(lit, w, h, shadow_map=size, shadow_filter=filt, gbuffer=fu.gbuffer)
    floor = fu.gbuffer.material_id == 0
    acne = floor & (np.abs(fs.color[..., 0] - fu.color[..., 0]) > 1e-6)
    rows.append({"scene": "lit plane facing the spot (acne)", "map": size, "filter": filt,
                 "acne_px": int(acne.sum()), "floor_px": int(floor.sum())})
    return rows


def run(ctx) -> dict:
    (w, h), (theta, phi), repeats = ((640, 360), (256, 128), 3) if ctx.quick else ((1920, 1080), (512, 512), 7)
    sizes = SIZES[:2] if ctx.quick else SIZES
    bar = ctx.bar(2 + len(sizes) * len(FILTERS), NAME)
    target = frame_costs(ctx.renderer, w, h, theta, phi, repeats)
    bar.advance("target frame")
    rows = accuracy(ctx.renderer, 320, 180, sizes, FILTERS, bar=bar)
    check = target_check(ctx.renderer, 320, 180)
    bar.advance("target check")
    bar.close()
    return {"target": target, "rows": rows, "check": check,
            "scene_note": f"Part A: {target['triangles']}-triangle sphere over a plane, {w}x{h}, Phong, one spot "
                          f"(2048², pcf3), interleaved, medians of {repeats}; the remade map's light moves "
                          "every frame. Part B: a grating of 0.015-wide bars over a floor under a low "
                          "directional light at 320x180, relit on one G-buffer; misclassified: floor pixels "
                          "whose lit/shadowed state differs from the ray cast, away from the shadow's edge. "
                          "Part C: the target's accuracy check at 320x180 (4k-triangle sphere)."}


if __name__ == "__main__":      # python -m bench.suites.shadows [--quick]: the numbers without the report
    import json
    import sys
    quick = "--quick" in sys.argv
    r = clshade.Renderer()
    size, mesh = ((640, 360), (256, 128)) if quick else ((1920, 1080), (512, 512))
    print(json.dumps(frame_costs(r, *size, *mesh, repeats=3 if quick else 7), indent=1))
    if "--target" in sys.argv:
        sys.exit(0)
    for row in accuracy(r, 320, 180, SIZES[:2] if quick else SIZES, FILTERS):
        print(json.dumps(row))
    for row in target_check(r, 320, 180):
        print(json.dumps(row))
