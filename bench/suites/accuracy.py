"""Suite 1, accuracy vs time: shading {flat, gouraud, phong, toon} x precision
{double, float, fast} x tessellation (a UV sphere and a torus at 4 levels, and
pyvista's bundled airplane), one frame each.

Reference image per shape: the float64 numpy oracle (clshade.reference.render),
per-pixel Phong, on the finest level, with analytic normals (the sphere's
vertex normals are exact at every level; the torus levels carry the
library's averaged normals and the reference exact ones; the airplane has no
finer version and is its own reference).  Errors on displayed values (RGB
clamped to [0, 1]): RMSE, max abs, PSNR; the specular highlight energy lost is
1 - E(test)/E(ref) where E is the summed luminance of a render with ambient and
diffuse reflectivity set to 0 (the lighting is linear in ka, kd, ks, so that
render is exactly the specular term of the same shading mode and precision).
Time per frame: wall clock of Renderer.render (raster, upload, shade,
download), median of the repeats after a warm-up; kernel time from profiling
events, both recorded."""
from __future__ import annotations

import numpy as np

from clshade import reference, shapes

from .. import common

NAME = "accuracy"
SHADINGS = clshade.SHADINGS
PRECISIONS = ("double",) + tuple(p for p in clshade.PRECISIONS if p != "double")   # the reference first

FULL = {"size": (1920, 1080), "repeats": 3,
        "sphere": [(16, 8), (48, 24), (128, 64), (512, 256)],
        "torus": [(24, 12), (64, 32), (160, 80), (640, 320)]}
QUICK = {"size": (480, 270), "repeats": 2,
         "sphere": [(8, 4), (16, 8), (32, 16), (96, 48)],
         "torus": [(12, 6), (24, 12), (48, 24), (128, 64)]}
REAL_MESH = "airplane"


def _meshes(cfg):
    """(shape, level label, triangles, mesh, reference mesh) for every test mesh."""
    out = []
    ref_sphere = shapes.sphere(1.0, *cfg["sphere"][-1])
    for theta, phi in cfg["sphere"]:
        m = shapes.sphere(1.0, theta, phi)
        out.append(("sphere", f"{theta}x{phi}", m, ref_sphere))
    finest = cfg["torus"][-1]
    ref_torus = common.torus_analytic_normals(shapes.torus(1.0, 0.35, *finest))
    for u, v in cfg["torus"]:
        m = shapes.torus(1.0, 0.35, u, v)
        out.append(("torus", f"{u}x{v}", m, ref_torus))
    real = shapes.bundled(REAL_MESH)
    out.append(("mesh", REAL_MESH, real, real))
    return out


def _kind(shape):
    return {"sphere": "sphere", "torus": "torus"}.get(shape, "mesh")


def run(ctx) -> dict:
    cfg = QUICK if ctx.quick else FULL
    width, height = cfg["size"]
    repeats = cfg["repeats"]
    meshes = _meshes(cfg)
    check = getattr(getattr(ctx.renderer, "programs", None), "supports_double", None)
    supports_double = check() if check else bool(ctx.renderer.device.double_fp_config)
    precisions = [p for p in PRECISIONS if p != "double" or supports_double]
    notes = [] if supports_double else ["device has no cl_khr_fp64: precision 'double' skipped"]
    n_refs = len({id(r) for *_, r in meshes})
    bar = ctx.bar(n_refs + len(meshes) * len(SHADINGS) * len(precisions), NAME)
    memo = common.RasterMemo()
    refs = {}
    rows = []
    heat = {}
    for shape, level, mesh, ref_mesh in meshes:
        kind = _kind(shape)
        if id(ref_mesh) not in refs:
            ref_scene = common.object_scene(ref_mesh, kind=kind)
            spec_scene = common.object_scene(ref_mesh, common.specular_only(common.SHINY), kind=kind)
            color, gb = reference.render(ref_scene, width, height, "phong")
            spec, _ = reference.render(spec_scene, width, height, "phong")
            refs[id(ref_mesh)] = (color, common.highlight_energy(spec), gb.face_id >= 0)
            bar.advance(f"reference {shape}")
        ref_color, ref_energy, ref_cover = refs[id(ref_mesh)]
        scene = common.object_scene(mesh, kind=kind)
        spec_scene = common.object_scene(mesh, common.specular_only(common.SHINY), kind=kind)
        for precision in precisions:
            for shading in SHADINGS:
                args = dict(shading=shading, precision=precision)
                with memo:                                   # warm-up: kernel build, caches
                    ctx.renderer.render(scene, width, height, **args)
                frames = [ctx.renderer.render(scene, width, height, **args) for _ in range(repeats)]
                with memo:
                    spec = ctx.renderer.render(spec_scene, width, height, **args).color
                t = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
                color = frames[-1].color
                err = common.image_errors(color, ref_color)
                energy = common.highlight_energy(spec)
                cover = frames[-1].gbuffer.face_id >= 0
                rows.append({
                    "shape": shape, "level": level, "triangles": int(mesh.n_faces),
                    "vertices": int(mesh.n_vertices), "shading": shading, "precision": precision,
                    "frame_ms": t["total"] * 1e3, "kernel_ms": t["kernel"] * 1e3,
                    "frame": common.spread([f.timings["total"] for f in frames]),
                    "raster_ms": t["raster"] * 1e3, "shade_ms": t["shade"] * 1e3,
                    "upload_ms": t["upload"] * 1e3, "download_ms": t["download"] * 1e3,
                    **err,
                    "highlight_energy_lost": 1.0 - energy / ref_energy if ref_energy > 0 else None,
                    "coverage_mismatch_px": int(np.count_nonzero(cover != ref_cover)),
                })
                if precision == "float" and shading in ("gouraud", "phong"):
                    heat[(shape, level, shading)] = color
                bar.advance(f"{shape} {level} {shading} {precision}")
    bar.close()
    images = _heatmaps(ctx, heat, [(s, lv) for s, lv, *_ in meshes])
    return {
        "size": [width, height],
        "size_note": f"quick run: {width}x{height} instead of 1920x1080, coarser levels" if ctx.quick else "",
        "repeats": repeats, "warmup": 1,
        "scene": "one object, material ka 0.2 kd (0.8,0.3,0.1) ks 1 shininess 80; one point light "
                 "(3,4,5) world; Blinn specular",
        "reference": "clshade.reference.render (float64 numpy), per-pixel Phong, finest level, analytic "
                     "normals (sphere, torus); the airplane is its own reference",
        "levels": {"sphere": [f"{a}x{b}" for a, b in cfg["sphere"]],
                   "torus": [f"{a}x{b}" for a, b in cfg["torus"]], "mesh": [REAL_MESH]},
        "rows": rows,
        "heatmaps": images,
        "notes": notes,
    }


def _heatmaps(ctx, heat, levels):
    """Signed luminance of Gouraud minus Phong (float) for the second level of
    each shape: where Mach bands and lost highlights show."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    out = []
    ctx.image_dir.mkdir(parents=True, exist_ok=True)
    wanted = []
    for shape in ("sphere", "torus"):
        lv = [lvl for s, lvl in levels if s == shape]
        if len(lv) > 1:
            wanted.append((shape, lv[1]))
    wanted += [(s, lvl) for s, lvl in levels if s not in ("sphere", "torus")]
    fig, axes = plt.subplots(1, len(wanted), figsize=(5.2 * len(wanted), 3.4), squeeze=False)
    for ax, (shape, level) in zip(axes[0], wanted):
        g, p = heat.get((shape, level, "gouraud")), heat.get((shape, level, "phong"))
        if g is None or p is None:
            continue
        d = common.luminance(np.clip(g[..., :3], 0, 1)) - common.luminance(np.clip(p[..., :3], 0, 1))
        lim = max(float(np.max(np.abs(d))), 1e-6)
        im = ax.imshow(d, cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
        ax.set_title(f"Gouraud - Phong, {shape} {level}", fontsize=9)
        ax.set_axis_off()
        fig.colorbar(im, ax=ax, fraction=0.03, pad=0.02, label="luminance")
    fig.tight_layout()
    path = ctx.image_dir / "gouraud_minus_phong.png"
    fig.savefig(path, dpi=80)
    plt.close(fig)
    out.append(path.name)
    return out
