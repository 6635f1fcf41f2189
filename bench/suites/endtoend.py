"""Suite 3, end to end vs VTK and moderngl: the same mesh, camera and lights,
a whole frame each, in the same run.

clshade: Renderer.render wall clock (raster, upload, shade, download into a
numpy image), Phong, Gouraud and flat, float precision, reflect-vector
specular (specular='phong', VTK's model); median of repeats
after a warm-up.  VTK: a pyvista Plotter(off_screen=True) with the same
triangles and vertex normals, camera (eye, focal point, up, vertical view
angle), one positional scene light at the same place with no cone and no
attenuation, the same material (Phong-style, specular power = shininess),
smooth shading; timed as an explicit render-window Render() plus reading the RGB image
back (vtkWindowToImageFilter; pyvista's screenshot() alone would return the
cached image without drawing).  "first" is a new plotter through its first screenshot
(scene set-up, upload to OpenGL); "frame" is a repeated screenshot, median
after a warm-up.  The ratio vtk/clshade above 1 means clshade is faster.

moderngl (bench/peers/moderngl_peer.py): a standalone EGL context (Mesa's
llvmpipe without a GPU) drawing the same triangles with the same
per-fragment Blinn-Phong as clshade's Phong frame (specular='blinn', the
default) into an RGBA32F framebuffer and reading the float RGBA back; with 1
light and with 8 (attenuated point lights).  Each is timed with back-face
culling where it is exact (closed mesh) and without; the faster is the
headline.  Equal work is checked: the RMSE and max abs difference of its
image against clshade's frame are recorded.  Without moderngl or EGL the
peer is skipped and the record says why.

Also the Gouraud vs Phong ratio on the same frame, where pixels far outnumber
vertices (a 4k-triangle sphere filling most of the frame), with 1 and 8
lights (Blinn specular, clshade's default).  Whole frames use clshade's default rasterizer (the record names it)."""
from __future__ import annotations

import os
import time

import numpy as np

from clshade import shapes

from .. import common, rasterizers
from ..peers import moderngl_peer

NAME = "endtoend"


def _vtk_gl_info(plotter) -> str:
    try:
        caps = plotter.ren_win.ReportCapabilities()
        for line in caps.splitlines():
            if "renderer string" in line.lower():
                return line.split(":", 1)[1].strip()
    except Exception:
        pass
    return "?"


def _quiet_vtk():
    try:
        import vtk
        vtk.vtkObject.GlobalWarningDisplayOff()
        vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_OFF)
    except Exception:
        pass


def vtk_frames(scene, width, height, repeats):
    """(first-frame seconds, median frame seconds, image, GL renderer)."""
    import pyvista as pv
    _quiet_vtk()
    obj = scene.objects[0]
    mesh = obj.mesh
    verts = (obj.model[:3, :3] @ mesh.vertices.T).T + obj.model[:3, 3]
    normals = (np.linalg.inv(obj.model[:3, :3]).T @ mesh.vertex_normals.T).T
    faces = np.hstack([np.full((mesh.n_faces, 1), 3, np.int64), mesh.faces.astype(np.int64)]).ravel()
    light = scene.lights[0]
    mat = obj.material
    cam = scene.camera
    t0 = time.perf_counter()
    poly = pv.PolyData(verts, faces)
    poly.point_data["Normals"] = normals
    poly.point_data.active_normals_name = "Normals"
    p = pv.Plotter(off_screen=True, window_size=(width, height), lighting="none")
    p.background_color = scene.background[:3]
    p.add_mesh(poly, color=mat.diffuse[:3], ambient=1.0, diffuse=1.0, specular=1.0,
               specular_power=mat.shininess, smooth_shading=True, show_scalar_bar=False,
               interpolation="phong")
    actor_prop = p.renderer.actors[list(p.renderer.actors)[0]].prop
    actor_prop.ambient_color = tuple(np.multiply(mat.ambient[:3], light.ambient[:3]))
    actor_prop.specular_color = tuple(np.multiply(mat.specular[:3], light.specular[:3]))
    vl = pv.Light(position=light.position[:3], focal_point=cam.at, light_type="scene light",
                  color=light.diffuse[:3], positional=True, cone_angle=180, attenuation_values=(1, 0, 0))
    p.add_light(vl)
    p.camera.position = cam.eye
    p.camera.focal_point = cam.at
    p.camera.up = cam.up
    p.camera.view_angle = cam.fov_y
    p.camera.clipping_range = (cam.near, cam.far)
    import vtk
    from vtk.util.numpy_support import vtk_to_numpy
    grab = vtk.vtkWindowToImageFilter()
    grab.SetInput(p.ren_win)
    grab.SetInputBufferTypeToRGB()
    grab.ReadFrontBufferOff()

    def frame():
        # pyvista's screenshot() returns the last image without drawing again
        # once nothing changed: render explicitly, then read the pixels back.
        p.ren_win.Render()
        grab.Modified()
        grab.Update()
        out = grab.GetOutput()
        w, h, _ = out.GetDimensions()
        return vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)[::-1]

    img = frame()
    first = time.perf_counter() - t0
    times, img = common.timed(frame, repeats, warmup=1)
    info = _vtk_gl_info(p)
    p.close()
    return first, common.median(times), img, info


def clshade_frames(renderer, scene, width, height, repeats, shading, specular="phong"):
    """(median of each stage, spread of the frame time, last frame).  The VTK
    comparison uses specular='phong' (VTK's reflect-vector model), the
    moderngl one 'blinn'."""
    args = dict(shading=shading, specular=specular)
    renderer.render(scene, width, height, **args)          # warm-up (build)
    frames = [renderer.render(scene, width, height, **args) for _ in range(repeats)]
    stages = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
    stages["outside"] = common.median([common.outside_raster_and_shade(f.timings) for f in frames])
    return stages, common.spread([f.timings["total"] for f in frames]), frames[-1]


def _time_moderngl(gl_ctx, scene, width, height, repeats, warmup, cull, frame, variants):
    """Time moderngl with or without back-face culling into variants[key],
    with its image's difference from clshade's frame."""
    key = "cull_back_faces" if cull else "no_culling"
    t0 = time.perf_counter()
    try:
        peer = moderngl_peer.PhongFrames(scene, width, height, cull_back_faces=cull, ctx=gl_ctx)
    except moderngl_peer.UnsupportedScene as exc:
        variants[key] = {"skipped": str(exc)}
        return
    try:
        peer.frame()
        # set-up (program, buffers, vertex array, framebuffer) and the first frame, not counted below
        first = time.perf_counter() - t0
        times, image = common.timed(peer.frame, repeats, warmup=max(warmup - 1, 0))
        image = image.copy()
    finally:
        peer.release()
    errors = common.image_errors(image, frame.color)
    raw = np.abs(image - frame.color)
    variants[key] = {**common.spread(times), "setup_and_first_frame_s": first, "front_face": peer.front_face,
                     **{f"image_{k}": v for k, v in errors.items()},
                     "raw_max_abs": float(raw.max()),
                     "pixels_differing_1e-3": int(np.count_nonzero(raw.max(axis=-1) > 1e-3))}


def moderngl_comparison(renderer, scene, width, height, repeats, warmup=2) -> dict:
    """clshade's Blinn-Phong frame and moderngl's of the same scene: times
    (n, median, IQR), the image difference, and the ratio (moderngl time ÷
    clshade time: above 1 clshade is faster)."""
    stages, total, frame = clshade_frames(renderer, scene, width, height, repeats, "phong", "blinn")
    out = {"lights": len(scene.lights), "clshade_s": total["median"], "clshade": total, "clshade_stages": stages}
    variants = {}
    # A context of its own for each comparison: once VTK has drawn through its
    # EGL context, an older moderngl context can no longer make programs.
    gl_ctx = moderngl_peer.create_context()
    try:
        for cull in (True, False):
            _time_moderngl(gl_ctx, scene, width, height, repeats, warmup, cull, frame, variants)
    finally:
        gl_ctx.release()
    out["moderngl"] = variants
    timed = {k: v for k, v in variants.items() if "median" in v}
    if timed:
        best = min(timed, key=lambda k: timed[k]["median"])
        out.update(moderngl_best=best, moderngl_s=timed[best]["median"],
                   vs_moderngl=timed[best]["median"] / total["median"])
    return out, frame


MODERNGL_LIGHTS = (1, 8)


def _gl_record(notes) -> dict:
    """The moderngl peer's driver record (Mesa version, renderer), or why it
    cannot run ({'error': ...}, and a note)."""
    try:
        gl_ctx = moderngl_peer.create_context()
    except moderngl_peer.Unavailable as exc:
        notes.append(f"moderngl peer skipped: {exc}")
        return {"error": str(exc)}
    try:
        return {**moderngl_peer.gl_info(gl_ctx), "lp_num_threads": os.environ.get("LP_NUM_THREADS")}
    finally:
        gl_ctx.release()


def run(ctx) -> dict:
    if ctx.quick:
        width, height, repeats, sphere_res = 640, 360, 2, (224, 112)
    else:
        width, height, repeats, sphere_res = 1920, 1080, 7, common.SPHERE_520K
    cases = [("sphere", shapes.sphere(1.0, *sphere_res), "sphere"),
             ("airplane", shapes.bundled("airplane"), "mesh")]
    notes = []
    gl_record = _gl_record(notes)
    bar = ctx.bar(len(cases) * (4 + len(MODERNGL_LIGHTS)) + 4, NAME)
    rows = []
    images = {}
    for label, mesh, kind in cases:
        scene = common.object_scene(mesh, kind=kind)
        row = {"mesh": label, "triangles": int(mesh.n_faces), "vertices": int(mesh.n_vertices),
               "width": width, "height": height}
        for shading in ("phong", "gouraud", "flat"):
            stages, total, frame = clshade_frames(ctx.renderer, scene, width, height, repeats, shading)
            row[f"clshade_{shading}_s"] = stages["total"]
            row[f"clshade_{shading}"] = total
            row[f"clshade_{shading}_stages"] = stages
            if shading == "phong":
                images[label] = frame.to_uint8()[..., :3]
                row["covered_pixels"] = int(np.count_nonzero(frame.gbuffer.face_id >= 0))
            bar.advance(f"{label} clshade {shading}")
        try:
            first, steady, img, gl = vtk_frames(scene, width, height, repeats)
            row.update(vtk_first_s=first, vtk_frame_s=steady, vtk_gl_renderer=gl,
                       vs_vtk=steady / row["clshade_phong_s"],
                       vs_vtk_first=first / row["clshade_phong_s"])
            images[label + "_vtk"] = img[..., :3]
        except Exception as exc:         # no OpenGL: say so, keep the rest
            row["vtk_error"] = f"{type(exc).__name__}: {exc}"
        bar.advance(f"{label} vtk")
        row["phong_over_gouraud"] = row["clshade_phong_s"] / row["clshade_gouraud_s"]
        row["moderngl_rows"] = []
        for n_lights in MODERNGL_LIGHTS:
            if "error" not in gl_record:
                lit = common.object_scene(mesh, kind=kind, lights=common.ring_lights(n_lights))
                try:
                    result, _ = moderngl_comparison(ctx.renderer, lit, width, height, repeats)
                    row["moderngl_rows"].append(result)
                except Exception as exc:     # a driver failure loses this peer only
                    row["moderngl_rows"].append({"lights": n_lights, "error": f"{type(exc).__name__}: {exc}"})
            bar.advance(f"{label} moderngl, {n_lights} light(s)")
        rows.append(row)
    # Gouraud vs Phong where pixels far outnumber vertices, 1 and 8 lights.
    gp_mesh = shapes.sphere(1.0, *common.SPHERE_4K)
    gp_rows = []
    for n_lights in (1, 8):
        gp_scene = common.object_scene(gp_mesh, kind="sphere", lights=common.ring_lights(n_lights))
        gp = {"mesh": "sphere %dx%d" % common.SPHERE_4K, "lights": n_lights, "triangles": int(gp_mesh.n_faces),
              "vertices": int(gp_mesh.n_vertices), "width": width, "height": height}
        for shading in ("phong", "gouraud"):
            stages, total, frame = clshade_frames(ctx.renderer, gp_scene, width, height, repeats, shading,
                                                  specular="blinn")     # clshade's default
            gp[shading] = stages
            gp[f"{shading}_frame"] = total
            bar.advance(f"gouraud vs phong, {n_lights} light(s): {shading}")
        gp["covered_pixels"] = int(np.count_nonzero(frame.gbuffer.face_id >= 0))
        gp["frame_ratio"] = gp["phong"]["total"] / gp["gouraud"]["total"]
        gp["shade_ratio"] = gp["phong"]["shade"] / gp["gouraud"]["shade"]
        gp["kernel_ratio"] = gp["phong"]["kernel"] / gp["gouraud"]["kernel"]
        gp_rows.append(gp)
    bar.close()
    saved = _save_images(ctx, images)
    return {"size": [width, height], "repeats": repeats, "warmup": 1,
            "size_note": f"quick run: {width}x{height} and a {int(cases[0][1].n_faces)}-triangle sphere "
                         "instead of 1920x1080 and about 520k" if ctx.quick else "",
            "rows": rows, "gouraud_vs_phong": gp_rows[0], "gouraud_vs_phong_rows": gp_rows,
            "moderngl": gl_record, "rasterizers": rasterizers.record(), "notes": notes, "images": saved}


def _save_images(ctx, images):
    from PIL import Image
    ctx.image_dir.mkdir(parents=True, exist_ok=True)
    pairs = [(k, k + "_vtk") for k in images if not k.endswith("_vtk") and k + "_vtk" in images]
    if not pairs:
        return []
    rows = []
    for a, b in pairs:
        rows.append(np.concatenate([images[a], images[b]], axis=1))
    big = np.concatenate(rows, axis=0)
    img = Image.fromarray(big)
    img.thumbnail((1280, 1280))
    path = ctx.image_dir / "clshade_vs_vtk.png"
    img.save(path, optimize=True)
    return [path.name]
