"""Suite 6, stages: the host rasterizer's triangles/s and fragments/s, and
the shares of raster, upload, shade and download in a whole frame, for each
shading mode (float), on the 520k-triangle sphere at 1920x1080; and a
frame's time outside rasterization and shading (plan, kernel look-up, buffer
set-up, readback: total - raster - shade).

Once per rasterizer that clshade's public switch offers
(bench/rasterizers.py: Renderer(rasterizer=...) or render(...,
rasterizer=...)): numpy (before) and numba (after) side by side in the same
run.  Without a switch, clshade's default rasterizer only, and the record
says so.

fragments/s counts covered pixels of the final G-buffer per raster second
(the rasterizer's internal fragment count, before the depth test, is not
exposed)."""
from __future__ import annotations

import numpy as np

from clshade import SHADINGS, shapes

from .. import common, rasterizers

NAME = "stages"
PARTS = ("raster", "upload", "shade", "download")


def _rows(renderer, render_args, scene, mesh, w, h, repeats, bar, label) -> list:
    rows = []
    for shading in SHADINGS:
        renderer.render(scene, w, h, shading=shading, **render_args)          # warm-up
        frames = common.user_loop(lambda: renderer.render(scene, w, h, shading=shading, **render_args),
                                  repeats)
        t = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
        outside = common.spread([common.outside_raster_and_shade(f.timings) for f in frames])
        covered = int(np.count_nonzero(frames[-1].gbuffer.face_id >= 0))
        accounted = sum(t[p] for p in PARTS)
        rows.append({"shading": shading, **{f"{k}_s": v for k, v in t.items()},
                     **{f"{p}_share": t[p] / t["total"] for p in PARTS},
                     "other_share": max(t["total"] - accounted, 0.0) / t["total"],
                     "total": common.spread([f.timings["total"] for f in frames]),
                     "raster": common.spread([f.timings["raster"] for f in frames]),
                     "outside_raster_shade_s": outside["median"], "outside_raster_shade": outside,
                     "covered_pixels": covered,
                     "raster_triangles_per_s": mesh.n_faces / t["raster"],
                     "raster_fragments_per_s": covered / t["raster"]})
        bar.advance(f"{label}: {shading}")
    return rows


def run(ctx) -> dict:
    if ctx.quick:
        (w, h), res, r = (640, 360), (224, 112), 3
    else:
        (w, h), res, r = (1920, 1080), common.SPHERE_520K, 10
    mesh = shapes.sphere(1.0, *res)
    scene = common.object_scene(mesh, kind="sphere")
    choices = rasterizers.frame_choices()
    bar = ctx.bar(len(SHADINGS) * len(choices), NAME)
    tables, failed = [], {}
    for choice in choices:
        name = rasterizers.label(choice)
        try:
            renderer, render_args = rasterizers.renderer_for(ctx, choice)
            tables.append({"rasterizer": name, "rows": _rows(renderer, render_args, scene, mesh, w, h, r, bar, name)})
        except Exception as exc:       # a rasterizer the switch refuses loses its own table only
            failed[name] = f"{type(exc).__name__}: {exc}"
    bar.close()
    if not tables:
        raise RuntimeError(f"no rasterizer rendered: {failed}")
    return {"size": [w, h], "triangles": int(mesh.n_faces), "repeats": r, "warmup": 1,
            # the first table's rows, where earlier reports read them
            "rows": tables[0]["rows"], "tables": tables, "failed": failed, "rasterizers": rasterizers.record(),
            "size_note": f"quick run: {w}x{h}, {mesh.n_faces} triangles" if ctx.quick else ""}
