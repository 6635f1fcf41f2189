"""Suite 1, accuracy vs time: shading {flat, gouraud, phong, toon} x precision
{double, float, fast} x tessellation (a UV sphere and a torus at 4 levels, and
pyvista's bundled airplane), one frame each.

References.  Sphere: the analytic sphere (bench/analytic.py), s x s
subsamples per pixel, each an exact ray-sphere hit in float64 lit by
clshade.reference.shade_points: no tessellation and no aliasing, so every
level, the finest included, is judged against the truth.  Torus: the float64
oracle (clshade.reference.render) on the finest level with exact normals.
Airplane: the oracle on the mesh itself (no finer version).  Phong, Gouraud
and flat frames are scored against the Phong reference; toon frames against
the toon reference (the same bands): toon is a different image, not a worse
Phong.

Errors on displayed values (RGB clamped to [0, 1]): RMSE, max abs, PSNR,
over all pixels and apart over interior and silhouette pixels (sphere: by
the analytic coverage, every subsample hit vs some; torus and airplane:
the pixels beside the reference's coverage boundary are the silhouette;
interior pixels are also covered by the frame judged, so that pixels a
coarse polygon leaves empty, counted apart as coverage_mismatch_px, do not
hide the shading error inside).  Highlights:
per-pixel loss and gain of the specular term against the reference's
(common.specular_difference: a render with ambient and diffuse reflectivity
0 is exactly the specular term, the lighting being linear in ka, kd, ks).
Time per frame: wall clock of Renderer.render (raster, upload, shade,
download), median of the repeats after a warm-up, with its spread; kernel
time from profiling events."""
from __future__ import annotations

import numpy as np

import clshade
from clshade import antialias, reference, shapes

from .. import analytic, common

NAME = "accuracy"
SHADINGS = clshade.SHADINGS
PRECISIONS = ("double",) + tuple(p for p in clshade.PRECISIONS if p != "double")   # the reference first

FULL = {"size": (1920, 1080), "repeats": 3, "subsamples": 3, "edge_subsamples": 8,
        "sphere": [(16, 8), (48, 24), (128, 64), (512, 256)],
        "torus": [(24, 12), (64, 32), (160, 80), (640, 320)],
        # the antialiasing axis: these sphere levels also at 4, 9 and 16 samples per pixel
        "aa_levels": [(128, 64), (512, 256)], "aa_samples": (4, 9, 16)}
QUICK = {"size": (480, 270), "repeats": 2, "subsamples": 4, "edge_subsamples": 8,
         "sphere": [(8, 4), (16, 8), (32, 16), (96, 48)],
         "torus": [(12, 6), (24, 12), (48, 24), (128, 64)],
         "aa_levels": [(96, 48)], "aa_samples": (4, 16)}
#: shadings and precision of the antialiasing rows (the others change no edge)
AA_SHADINGS = ("phong", "flat")
AA_PRECISION = "float"
REAL_MESH = "airplane"


def _meshes(cfg):
    """(shape, level label, mesh, reference mesh, antialiased) for every test mesh."""
    out = []
    ref_sphere = shapes.sphere(1.0, *cfg["sphere"][-1])
    for theta, phi in cfg["sphere"]:
        m = shapes.sphere(1.0, theta, phi)
        out.append(("sphere", f"{theta}x{phi}", m, ref_sphere, (theta, phi) in cfg["aa_levels"]))
    finest = cfg["torus"][-1]
    ref_torus = common.torus_analytic_normals(shapes.torus(1.0, 0.35, *finest))
    for u, v in cfg["torus"]:
        m = shapes.torus(1.0, 0.35, u, v)
        out.append(("torus", f"{u}x{v}", m, ref_torus, False))
    real = shapes.bundled(REAL_MESH)
    out.append(("mesh", REAL_MESH, real, real, False))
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
    n_refs = len({id(m[3]) for m in meshes})
    aa_frames = sum(len(AA_SHADINGS) * len(cfg["aa_samples"]) for m in meshes if m[4])
    bar = ctx.bar(n_refs + len(meshes) * len(SHADINGS) * len(precisions) + aa_frames, NAME)
    refs = {}
    rows = []
    heat = {}
    spec_material = common.specular_only(common.SHINY)
    for shape, level, mesh, ref_mesh, antialiased in meshes:
        kind = _kind(shape)
        if id(ref_mesh) not in refs:
            refs[id(ref_mesh)] = _reference(shape, ref_mesh, kind, width, height, cfg, spec_material)
            bar.advance(f"reference {shape}")
        ref = refs[id(ref_mesh)]
        scene = common.object_scene(mesh, kind=kind)
        spec_scene = common.object_scene(mesh, spec_material, kind=kind)
        configs = [(precision, shading, 1) for precision in precisions for shading in SHADINGS]
        if antialiased:
            configs += [(AA_PRECISION, shading, n) for shading in AA_SHADINGS for n in cfg["aa_samples"]]
        for precision, shading, samples in configs:
            args = dict(shading=shading, precision=precision, samples=samples)
            warm = ctx.renderer.render(scene, width, height, **args)       # warm-up: kernel build, caches
            frames = common.user_loop(lambda: ctx.renderer.render(scene, width, height, **args), repeats)
            # the specular-only frame relights the warm-up's G-buffer (same geometry)
            spec = ctx.renderer.render(spec_scene, width, height, gbuffer=warm.gbuffer, **args).color
            del warm
            t = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
            color = frames[-1].color
            target = ref["toon"] if shading == "toon" else ref["phong"]
            err = common.image_errors(color, target)
            cover = _pixel_coverage(frames[-1].gbuffer, samples)
            # interior: inside the reference's outline and covered by this frame too, so
            # that it measures shading, not the pixels a coarse polygon leaves empty
            # (those are counted by coverage_mismatch_px)
            masks = {"interior": ref["regions"]["interior"] & cover, "silhouette": ref["regions"]["silhouette"]}
            regions = {name: common.image_errors(color, target, mask) for name, mask in masks.items()}
            highlight = common.specular_difference(spec, ref["spec"])
            rows.append({
                "shape": shape, "level": level, "triangles": int(mesh.n_faces),
                "vertices": int(mesh.n_vertices), "shading": shading, "precision": precision,
                "samples": samples,
                "bytes_per_sample": antialias.bytes_per_sample(precision),
                "frame_mib": antialias.bytes_per_sample(precision) * samples * width * height / 2 ** 20,
                "reference": "toon" if shading == "toon" else "phong",
                "frame_ms": t["total"] * 1e3, "kernel_ms": t["kernel"] * 1e3,
                "frame": common.spread([f.timings["total"] for f in frames]),
                "raster_ms": t["raster"] * 1e3, "shade_ms": t["shade"] * 1e3,
                "upload_ms": t["upload"] * 1e3, "download_ms": t["download"] * 1e3,
                **err,
                **{f"{name}_{k}": v for name, e in regions.items() for k, v in e.items()},
                "highlight_lost": highlight["lost"], "highlight_gained": highlight["gained"],
                "coverage_mismatch_px": int(np.count_nonzero(cover != ref["cover"])),
            })
            if precision == "float" and shading in ("gouraud", "phong") and samples == 1:
                heat[(shape, level, shading)] = color
            del frames
            bar.advance(f"{shape} {level} {shading} {precision} {samples} spp")
    bar.close()
    images = _heatmaps(ctx, heat, [(s, lv) for s, lv, *_ in meshes])
    return {
        "size": [width, height],
        "size_note": f"quick run: {width}x{height} instead of 1920x1080, coarser levels" if ctx.quick else "",
        "repeats": repeats, "warmup": 1,
        "scene": "one object, material ka 0.2 kd (0.8,0.3,0.1) ks 1 shininess 80; one point light "
                 "(3,4,5) world; Blinn specular",
        "reference": f"sphere: the analytic sphere, {cfg['subsamples']}x{cfg['subsamples']} ray-sphere "
                     f"subsamples per pixel ({cfg['edge_subsamples']}x{cfg['edge_subsamples']} = "
                     f"{cfg['edge_subsamples'] ** 2} at the pixels the outline may cross) in float64, lit by "
                     "clshade.reference.shade_points (bench/analytic.py); "
                     "torus: clshade.reference.render (float64) on the finest level with exact normals; airplane: "
                     "its own reference; toon frames against the toon reference, the others against Phong",
        "subsamples": cfg["subsamples"], "edge_subsamples": cfg["edge_subsamples"],
        "antialiasing": {"levels": [f"{a}x{b}" for a, b in cfg["aa_levels"]], "samples": list(cfg["aa_samples"]),
                         "shadings": list(AA_SHADINGS), "precision": AA_PRECISION,
                         "grid": "ordered k x k (clshade.antialias), shaded per sample, box-filter resolve"},
        "levels": {"sphere": [f"{a}x{b}" for a, b in cfg["sphere"]],
                   "torus": [f"{a}x{b}" for a, b in cfg["torus"]], "mesh": [REAL_MESH]},
        "rows": rows,
        "heatmaps": images,
        "notes": notes,
    }


def _pixel_coverage(gbuffer, samples: int) -> np.ndarray:
    """(H, W) bool: the pixels at least half of whose samples are covered (the
    reference's rule), from a G-buffer at samples per pixel."""
    covered = gbuffer.face_id >= 0
    k = antialias.grid_factor(samples)
    if k == 1:
        return covered
    h, w = covered.shape[0] // k, covered.shape[1] // k
    return covered.reshape(h, k, w, k).mean(axis=(1, 3)) >= 0.5


def _reference(shape, ref_mesh, kind, width, height, cfg, spec_material) -> dict:
    """The reference images of one shape: Phong, toon, specular only; the
    reference coverage (covered where half a pixel or more is) and the
    interior and silhouette masks.  Sphere: the pixels the outline may cross
    are recomputed at edge_subsamples^2 (64) subsamples, so that the
    silhouette error of the antialiased rows is measured against a finer
    reference than they are."""
    scene = common.object_scene(ref_mesh, kind=kind)
    if shape == "sphere":
        s, fine = cfg["subsamples"], cfg["edge_subsamples"]
        phong, coverage = analytic.sphere_image(scene, width, height, s)
        edge = analytic.near_silhouette(coverage)
        phong, coverage = analytic.refine_edges(scene, phong, coverage, edge, fine)
        toon, _ = analytic.sphere_image(scene, width, height, s, toon=True)
        toon, _ = analytic.refine_edges(scene, toon, coverage, edge, fine, toon=True)
        spec, _ = analytic.sphere_image(scene, width, height, s, material=spec_material)
        spec, _ = analytic.refine_edges(scene, spec, coverage, edge, fine, material=spec_material)
        return {"phong": phong, "toon": toon, "spec": spec, "cover": coverage >= 0.5,
                "regions": analytic.regions(coverage)}
    phong, gb = reference.render(scene, width, height, "phong")
    toon, _ = reference.render(scene, width, height, "toon")
    spec, _ = reference.render(common.object_scene(ref_mesh, spec_material, kind=kind), width, height, "phong")
    cover = gb.face_id >= 0
    edge = common.edge_pixels(cover)
    return {"phong": phong, "toon": toon, "spec": spec, "cover": cover,
            "regions": {"interior": cover & ~edge, "silhouette": edge, "all": np.ones_like(cover)}}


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
