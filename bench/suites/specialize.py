"""Suite 8, specialize: what per-scene kernels and tiled shading buy.

Part A: uber kernel (specialize=False: every feature behind run-time
branches) against the specialised kernel, per-pixel Phong at full size, for a
matrix of scenes from "one point light, diffuse only" up; frame time (wall
clock), relight time (the same frame on its own G-buffer: plan, upload,
shade, download, no rasterization) and kernel time (profiling events),
medians after a warm-up.
Target (issue 5): at least 1.3x faster for one point light, diffuse only.

Part B: 1 ... 1024 range-limited point lights over a floor with objects,
brute force (every pixel loops over every light) against tiled (16x16 tiles,
lights culled per tile on the host).  Target: 1024 lights in at most 4x the
frame time of 8 lights (tiled)."""
from __future__ import annotations

import numpy as np

import clshade
from clshade import shapes
from clshade.transforms import translation

from .. import common

NAME = "specialize"
SHINY = dict(specular=(0.8, 0.8, 0.8), shininess=40)
MATTE = dict(specular=(0.0, 0.0, 0.0), shininess=40)

# (label, lights factory, material keywords)
SCENES = (
    ("1 point, diffuse only", lambda: [clshade.PointLight((2, 3, 4))], MATTE),
    ("1 point + specular", lambda: [clshade.PointLight((2, 3, 4))], SHINY),
    ("1 point + specular + attenuation", lambda: [clshade.PointLight((2, 3, 4), attenuation=(1, 0.05, 0.01))], SHINY),
    ("1 directional + specular", lambda: [clshade.PointLight((0.3, 1, 1, 0))], SHINY),
    ("1 spot + specular + attenuation", lambda: [clshade.SpotLight((0, 3, 2), (0, -1, -0.5), 30, 8,
                                                                   attenuation=(1, 0.05, 0.01))], SHINY),
    ("point + directional + spot, all features", lambda: [
        clshade.PointLight((2, 3, 4), attenuation=(1, 0.05, 0.01)), clshade.PointLight((0.3, 1, 1, 0)),
        clshade.SpotLight((0, 3, 2), (0, -1, -0.5), 30, 8)], SHINY),
    ("8 points, all features", lambda: [clshade.PointLight((3 * np.cos(a), 2, 3 * np.sin(a) + 2),
                                                           attenuation=(1, 0.05, 0.01))
                                        for a in np.linspace(0, np.pi, 8)], SHINY),
)
LIGHT_COUNTS = (1, 8, 64, 256, 1024)


def _object_scene(lights, material):
    mesh = shapes.sphere(1.0, 256, 128)
    cam = clshade.Camera.look_at((0, 0, 2.0), (0, 0, 0), (0, 1, 0), fov_y=60)   # the sphere fills most of the frame
    return clshade.Scene([clshade.Object(mesh, clshade.Material(**material))], lights, cam)


def many_lights_scene(n, seed=7):
    """A 20 x 20 floor with a grid of boxes; n range-limited point lights just above it."""
    rng = np.random.default_rng(seed)
    objs = [clshade.Object(shapes.plane(20.0, 8), clshade.Material(diffuse=(0.7, 0.7, 0.7), shininess=30))]
    for x in (-6, -2, 2, 6):
        for z in (-8, -4, 0):
            objs.append(clshade.Object(shapes.cube(1.2), clshade.Material(diffuse=(0.3, 0.5, 0.9), shininess=50),
                                       translation((x, 0.6, z))))
    lights = [clshade.PointLight((rng.uniform(-10, 10), rng.uniform(0.2, 1.5), rng.uniform(-10, 4)),
                                 ambient=(0, 0, 0), diffuse=tuple(rng.uniform(0.2, 1.0, 3)),
                                 specular=(0.5, 0.5, 0.5), attenuation=(1, 0.5, 1.0), range=1.5)
              for _ in range(n)]
    cam = clshade.Camera.look_at((0, 7, 9), (0, 0, -2), (0, 1, 0), fov_y=55)
    return clshade.Scene(objs, lights, cam)


def _time(renderer, scene, w, h, repeats, variants: dict) -> dict:
    """{key: medians of (frame s, kernel s, tile lists s, relight s: the frame
    again on its own G-buffer, no rasterization) and the last frame's plan}
    for each variant's render settings (variants: {key: render kwargs}).  The variants'
    frames are made in turns (a ratio of two blocks timed one after the other
    would carry whatever the machine did between them), as are their relights;
    the G-buffer to relight has its host planes made before timing, as any
    relight after the first finds them.

    Frames are timed as a user's loop makes them: only the frame being made
    is alive (the previous one let go, the G-buffers to relight not made
    yet), so the renderer reuses its arrays.  Keeping each variant's last
    frame and the two G-buffers to relight while timing frames went past the
    renderer's array pool (4 arrays per shape, 512 MB): every frame got fresh
    arrays and timed their page faults (the 1024-light tiled frame 418 ms,
    327 of them in the raster stage, against 191 ms)."""
    for key, kw in variants.items():
        renderer.render(scene, w, h, **kw)                           # warm-up: build, caches
    frames = {key: [] for key in variants}
    last: dict = {}
    for _ in range(repeats):
        for key, kw in variants.items():
            frame = renderer.render(scene, w, h, **kw)
            frames[key].append(dict(frame.timings))
            last[key] = frame.plan
            del frame
    first = {}          # the G-buffer each variant relights (its frame's colour is let go)
    for key, kw in variants.items():
        first[key] = renderer.render(scene, w, h, **kw).gbuffer
        first[key].position_planes
        renderer.render(scene, w, h, gbuffer=first[key], **kw)      # warm-up of the relight
    relit = {key: [] for key in variants}
    for _ in range(repeats):
        for key, kw in variants.items():
            relit[key].append(dict(renderer.render(scene, w, h, gbuffer=first[key], **kw).timings))
    return {key: (common.spread([t["total"] for t in frames[key]]),
                  common.spread([t["kernel"] for t in frames[key]]),
                  common.median([t.get("tiles", 0.0) for t in frames[key]]),
                  common.spread([t["total"] for t in relit[key]]), last[key]) for key in variants}


def _record(out: dict, key: str, timed: tuple):
    """Store _time's frame, kernel and relight medians (and their spreads:
    n, IQR, the samples in the order taken) in out under key; return (tile
    lists s, the last frame's plan)."""
    frame, kernel, tiles_s, relight, last = timed
    out[f"{key}_frame_s"], out[f"{key}_kernel_s"], out[f"{key}_relight_s"] = \
        frame["median"], kernel["median"], relight["median"]
    out[f"{key}_frame"], out[f"{key}_kernel"], out[f"{key}_relight"] = frame, kernel, relight
    return tiles_s, last


def _speedups(out: dict, slow: str, fast: str) -> None:
    """out's frame, relight and kernel speed-ups of variant fast over slow:
    the median of the rounds' ratios (common.paired_ratios: the variants'
    frames, and their relights, were made in turns), with their spread
    (*_ratios) and, for comparison, the ratio of the two medians
    (*_speedup_of_medians)."""
    for part in ("frame", "relight", "kernel"):
        paired = common.paired_ratios(out[f"{slow}_{part}"]["samples"], out[f"{fast}_{part}"]["samples"])
        out[f"{part}_ratios"] = paired
        out[f"{part}_speedup"] = paired["median"]
        out[f"{part}_speedup_of_medians"] = out[f"{slow}_{part}_s"] / out[f"{fast}_{part}_s"]


def run(ctx) -> dict:
    (w, h), repeats = ((640, 360), 2) if ctx.quick else ((1920, 1080), 10)
    counts = LIGHT_COUNTS[:4] if ctx.quick else LIGHT_COUNTS
    bar = ctx.bar(len(SCENES) * 2 + len(counts) * 2, NAME)
    rows = []
    for label, make_lights, material in SCENES:
        scene = _object_scene(make_lights(), material)
        out = {"scene": label}
        timed = _time(ctx.renderer, scene, w, h, repeats, {"uber": {"specialize": False},
                                                           "specialized": {"specialize": True}})
        for key in ("uber", "specialized"):
            _, plan = _record(out, key, timed[key])
        out["defines"] = " ".join(plan.defines)
        bar.advance(f"{label}", 2)
        _speedups(out, "uber", "specialized")
        rows.append(out)
    light_rows = []
    for n in counts:
        scene = many_lights_scene(n)
        out = {"lights": n}
        timed = _time(ctx.renderer, scene, w, h, repeats, {"brute": {"tiled": False}, "tiled": {"tiled": True}})
        for key in ("brute", "tiled"):
            tiles_s, plan = _record(out, key, timed[key])
            if key == "tiled":
                out["tiles_s"] = tiles_s
            out[f"{key}_kept_lights"] = len(plan.lights) + len(plan.tile_lights)
        bar.advance(f"{n} lights", 2)
        light_rows.append(out)
    bar.close()
    t8 = next((r for r in light_rows if r["lights"] == 8), None)
    for r in light_rows:
        if t8:
            r["tiled_vs_8"] = r["tiled_frame_s"] / t8["tiled_frame_s"]
            r["tiled_relight_vs_8"] = r["tiled_relight_s"] / t8["tiled_relight_s"]
    return {"size": [w, h], "repeats": repeats, "warmup": 1, "timed": "in turns", "rows": rows,
            "light_rows": light_rows,
            "size_note": f"quick run: {w}x{h}, up to {counts[-1]} lights" if ctx.quick else "",
            "scene_note": "Part A: 65k-triangle sphere filling the frame, per-pixel Phong (Blinn). "
                          "Part B: floor with 12 boxes, point lights of range 1.5 just above it."}
