"""Suite 5, stages: the host rasterizer's triangles/s and fragments/s, and
the shares of raster, upload, shade and download in a whole frame, for each
shading mode (float), on a sphere at one size.

fragments/s counts covered pixels of the final G-buffer per raster second
(the rasterizer's internal fragment count, before the depth test, is not
exposed)."""
from __future__ import annotations

import numpy as np

from clshade import SHADINGS, shapes

from .. import common

NAME = "stages"
PARTS = ("raster", "upload", "shade", "download")


def run(ctx) -> dict:
    if ctx.quick:
        (w, h), res, r = (640, 360), (224, 112), 2
    else:
        (w, h), res, r = (1920, 1080), (708, 354), 3
    mesh = shapes.sphere(1.0, *res)
    scene = common.object_scene(mesh, kind="sphere")
    bar = ctx.bar(len(SHADINGS), NAME)
    rows = []
    for shading in SHADINGS:
        ctx.renderer.render(scene, w, h, shading=shading)
        frames = [ctx.renderer.render(scene, w, h, shading=shading) for _ in range(r)]
        t = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
        covered = int(np.count_nonzero(frames[-1].gbuffer.face_id >= 0))
        accounted = sum(t[p] for p in PARTS)
        rows.append({"shading": shading, **{f"{k}_s": v for k, v in t.items()},
                     **{f"{p}_share": t[p] / t["total"] for p in PARTS},
                     "other_share": max(t["total"] - accounted, 0.0) / t["total"],
                     "covered_pixels": covered,
                     "raster_triangles_per_s": mesh.n_faces / t["raster"],
                     "raster_fragments_per_s": covered / t["raster"]})
        bar.advance(shading)
    bar.close()
    return {"size": [w, h], "triangles": int(mesh.n_faces), "repeats": r, "warmup": 1, "rows": rows,
            "size_note": f"quick run: {w}x{h}, {mesh.n_faces} triangles" if ctx.quick else ""}
