"""Suite 5, raster: the host rasterizer alone, for every backend clshade
offers (bench/rasterizers.py finds them at run time: "numpy" always,
"numba" where clshade.raster.rasterize takes backend="numba").

triangles:   UV spheres from 1k to 8M triangles at 1920x1080 (the quick run
             stops at 520k);
resolution:  the 520k-triangle sphere at 480p, 720p, 1080p, 1440p and 4K
             (the quick run stops at 1080p);
target:      3840x2160 with the 2M-triangle sphere (full run only).

Each point times clshade.raster.rasterize called as a one-object Phong
frame calls it (float32 planes, barycentrics made; position and normal
planes left to the device; material and depth planes left to their first
use, which a Phong frame without an outline never makes: FRAME_CALL, where
this clshade's rasterize has those switches), on the scene's eye-space
geometry with its hidden back faces skipped (Renderer's default), with the
default thread count.  One warm-up
call (its time kept as first_call_s), then n timed calls: median and IQR.
Each backend's calls run as one block, as a program using that backend
makes them: timed in turns (numpy, numba, numpy, ...), the 4K, 2M-triangle
point slowed numpy from 962 to 1649 ms a call and numba from 86 to 111 ms
(the other backend's G-buffer and temporaries in memory between calls),
which would have raised their ratio from 11.2x to 14.9x.
Every other backend's G-buffer is compared with numpy's (face ids and
barycentric planes).  A compiling backend (numba) compiles when it is
detected, on a small mesh, before any point is timed; what compilation
costs a program is in the resources suite's start-up record."""
from __future__ import annotations

import gc
import time

import numpy as np

from clshade import raster, shapes
from clshade.geometry import eye_space_geometry

from .. import common, rasterizers

NAME = "raster"

SPHERES = {"1k": (32, 16), "4k": common.SPHERE_4K, "16k": (128, 64), "65k": (256, 128), "260k": (512, 256),
           "520k": common.SPHERE_520K, "2M": common.SPHERE_2M, "8M": (2832, 1416)}
RESOLUTIONS = {"480p": (854, 480), "720p": (1280, 720), "1080p": (1920, 1080), "1440p": (2560, 1440),
               "4K": (3840, 2160)}
# 5 calls from 1.5M triangles (numpy takes 0.6-3.5 s a call there): a median of 3 moved with one slow call
FULL = {"spheres": list(SPHERES), "resolutions": list(RESOLUTIONS), "target": True, "repeats": 7,
        "repeats_large": 5}
QUICK = {"spheres": ["1k", "4k", "16k", "65k", "260k", "520k"], "resolutions": ["480p", "720p", "1080p"],
         "target": False, "repeats": 3, "repeats_large": 2}
LARGE_TRIANGLES = 1_500_000      # fewer repeats from here on: each call takes seconds with numpy
# the planes a one-object Phong frame leaves to their first use, where rasterize can leave them
FRAME_CALL = {name: False for name in ("material_ids", "depth") if rasterizers._parameter(raster.rasterize, name)}


def _geometry(sphere: str):
    mesh = shapes.sphere(1.0, *SPHERES[sphere])
    scene = common.object_scene(mesh, kind="sphere")
    return scene, eye_space_geometry(scene, cull_hidden=True)


def _time_backend(fn, geom, projection, width, height, repeats):
    """(record, G-buffer of the last call)."""
    def call():
        return fn(geom, projection, width, height, dtype=np.float32, attributes=False, barycentrics=True,
                  **FRAME_CALL)
    t0 = time.perf_counter()
    gb = call()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        gb = call()
        times.append(time.perf_counter() - t0)
    return {"first_call_s": first, **common.spread(times)}, gb


def _agreement(gb, reference) -> dict:
    """How a backend's G-buffer differs from numpy's."""
    face = np.count_nonzero(gb.face_id != reference.face_id)
    both = (gb.face_id == reference.face_id) & (gb.face_id >= 0)
    bary = float(np.max(np.abs(gb.bary_planes[:, both] - reference.bary_planes[:, both]), initial=0.0))
    return {"face_id_pixels_differing": int(face), "bary_max_abs_diff_where_same_face": bary}


def _point(backends, scene, geom, width, height, repeats) -> dict:
    """One (mesh, size) point for every backend."""
    projection = scene.camera.projection_matrix(width / height)
    hidden = 0 if geom.hidden_faces is None else int(np.count_nonzero(geom.hidden_faces))
    row = {"triangles": int(scene.objects[0].mesh.n_faces), "triangles_scanned": int(geom.n_faces) - hidden,
           "width": width, "height": height, "pixels": width * height}
    reference = None
    for name in backends:
        record, gb = _time_backend(rasterizers.rasterize(name), geom, projection, width, height, repeats)
        row[name] = record
        if name == "numpy":
            reference = gb
            row["covered_pixels"] = int(np.count_nonzero(gb.face_id >= 0))
        elif reference is not None:
            record.update(_agreement(gb, reference))
        del gb
    if "numpy" in backends:
        for name in backends:
            if name != "numpy":
                row[f"{name}_speedup"] = row["numpy"]["median"] / row[name]["median"]
    return row


def run(ctx) -> dict:
    cfg = QUICK if ctx.quick else FULL
    backends, missing = rasterizers.raster_backends()
    points = len(cfg["spheres"]) + len(cfg["resolutions"]) + int(cfg["target"])
    bar = ctx.bar(points, NAME)
    out = {"backends": list(backends), "backends_missing": missing, "threads": raster.raster_threads(),
           "repeats": cfg["repeats"], "repeats_large": cfg["repeats_large"], "warmup": 1,
           "call": {"dtype": "float32", "attributes": False, "barycentrics": True, **FRAME_CALL},
           "rasterizers": rasterizers.record()}

    def repeats_for(scene):
        return cfg["repeats_large"] if scene.objects[0].mesh.n_faces >= LARGE_TRIANGLES else cfg["repeats"]

    w, h = RESOLUTIONS["1080p"]
    rows = []
    for sphere in cfg["spheres"]:
        scene, geom = _geometry(sphere)
        rows.append({"mesh": f"sphere {sphere}", **_point(backends, scene, geom, w, h, repeats_for(scene))})
        del scene, geom
        gc.collect()
        bar.advance(f"{sphere} triangles")
    out["triangles"] = {"size": [w, h], "rows": rows}
    scene, geom = _geometry("520k")
    rows = []
    for res in cfg["resolutions"]:
        w, h = RESOLUTIONS[res]
        rows.append({"resolution": res, **_point(backends, scene, geom, w, h, repeats_for(scene))})
        bar.advance(res)
    out["resolution"] = {"mesh": "sphere 520k", "triangles": int(scene.objects[0].mesh.n_faces), "rows": rows}
    del scene, geom
    gc.collect()
    if cfg["target"]:
        scene, geom = _geometry("2M")
        w, h = RESOLUTIONS["4K"]
        out["target_4k_2m"] = {"mesh": "sphere 2M", **_point(backends, scene, geom, w, h, repeats_for(scene))}
        bar.advance("4K, 2M triangles")
    bar.close()
    if ctx.quick:
        out["size_note"] = ("quick run: spheres up to 520k triangles, resolutions up to 1080p, "
                            f"{cfg['repeats']} repeats, no 4K / 2M point")
    return out
