"""Suite 4, scaling: time per stage against pixels, triangles and lights,
with the log-log slope fitted to each stage (slope 1 = linear).

pixels:    a 16k-triangle sphere, Phong float, sizes from 256x256 up;
triangles: UV spheres from about 1k to 2M triangles at one size;
lights:    the kernel alone (profiling events) on a covered G-buffer, 1 to 256
           point lights.
Frame stages are Renderer.render's wall-clock timings, medians of repeats
after a warm-up; kernel is device time."""
from __future__ import annotations

import numpy as np

from clshade import shapes

from .. import common

NAME = "scaling"
STAGES = ("raster", "upload", "shade", "download", "total", "kernel")

FULL = {"repeats": 2,
        "pixels": [(256, 256), (640, 360), (1280, 720), (1920, 1080), (3840, 2160)],
        "triangles_size": (1920, 1080),
        "spheres": [(32, 16), (100, 50), (320, 160), (708, 354), (1416, 708)],
        "lights_size": (640, 360), "lights": [1, 4, 16, 64, 256]}
QUICK = {"repeats": 2,
         "pixels": [(256, 256), (512, 288), (960, 540)],
         "triangles_size": (640, 360),
         "spheres": [(32, 16), (100, 50), (224, 112), (448, 224)],
         "lights_size": (320, 180), "lights": [1, 4, 16, 64]}


def slope(xs, ys):
    xs, ys = np.asarray(xs, float), np.asarray(ys, float)
    ok = (xs > 0) & (ys > 0)
    if ok.sum() < 2:
        return None
    return float(np.polyfit(np.log(xs[ok]), np.log(ys[ok]), 1)[0])


def _frame_stages(renderer, scene, width, height, repeats):
    renderer.render(scene, width, height, shading="phong")
    frames = common.user_loop(lambda: renderer.render(scene, width, height, shading="phong"), repeats)
    return {**{k: common.median([f.timings[k] for f in frames]) for k in STAGES},
            "total_spread": common.spread([f.timings["total"] for f in frames])}


def run(ctx) -> dict:
    cfg = QUICK if ctx.quick else FULL
    r = cfg["repeats"]
    bar = ctx.bar(len(cfg["pixels"]) + len(cfg["spheres"]) + len(cfg["lights"]), NAME)
    out = {"repeats": r, "warmup": 1}
    mesh = shapes.sphere(1.0, 128, 64)
    scene = common.object_scene(mesh, kind="sphere")
    rows = []
    for w, h in cfg["pixels"]:
        rows.append({"width": w, "height": h, "pixels": w * h, **_frame_stages(ctx.renderer, scene, w, h, r)})
        bar.advance(f"{w}x{h}")
    out["pixels"] = {"mesh_triangles": mesh.n_faces, "rows": rows,
                     "slopes": {s: slope([x["pixels"] for x in rows], [x[s] for x in rows]) for s in STAGES}}
    w, h = cfg["triangles_size"]
    rows = []
    for theta, phi in cfg["spheres"]:
        m = shapes.sphere(1.0, theta, phi)
        rows.append({"triangles": m.n_faces, "vertices": m.n_vertices,
                     **_frame_stages(ctx.renderer, common.object_scene(m, kind="sphere"), w, h, r)})
        bar.advance(f"{m.n_faces} triangles")
    out["triangles"] = {"size": [w, h], "rows": rows,
                        "slopes": {s: slope([x["triangles"] for x in rows], [x[s] for x in rows]) for s in STAGES}}
    w, h = cfg["lights_size"]
    rows = []
    for n_lights in cfg["lights"]:
        sc = common.screen_filling_scene(n_lights)
        t, _, frame, method = ctx.renderer.kernel_seconds(sc, w, h, max(r, 2), shading="phong")
        rows.append({"lights": n_lights, "kernel": t, "kernel_spread": ctx.renderer.last_spread, "pixels": w * h,
                     "mpix_light_per_s": w * h * n_lights / t / 1e6})
        bar.advance(f"{n_lights} lights")
    out["lights"] = {"size": [w, h], "rows": rows, "kernel_timing": method,
                     "slopes": {"kernel": slope([x["lights"] for x in rows], [x["kernel"] for x in rows])}}
    bar.close()
    if ctx.quick:
        out["size_note"] = "quick run: smaller sizes, meshes and light counts than the full run"
    return out
