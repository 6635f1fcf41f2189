"""Suite 3, end to end vs VTK and moderngl: the same mesh, camera and lights,
a whole frame each, in the same run.

clshade: Renderer.render wall clock (raster, upload, shade, download into a
numpy image), Phong, Gouraud and flat, float precision, reflect-vector
specular (specular='phong', VTK's model); median of repeats after a
warm-up.  VTK (VTKFrames): a pyvista Plotter(off_screen=True) set up fairly
(no MSAA or FXAA, back-face culling on, one explicit Render() per frame,
counted by an observer, and a readback that does not render again: all
recorded); its frames and clshade's Phong frames are timed in turns
(common.interleaved), and the RMSE between the two images is recorded (the
lighting models differ in detail: VTK's ambient and its light's
intensity).  "first" on both sides: clshade, a new Renderer's first frame
in this process (kernel build included); VTK, a new Plotter through its
first readback.  The ratio vtk/clshade above 1 means clshade is faster.

moderngl (bench/peers/moderngl_peer.py): a standalone EGL context (Mesa's
llvmpipe without a GPU) drawing the same triangles with the same
per-fragment Blinn-Phong as clshade's Phong frame (specular='blinn', the
default) into an RGBA32F framebuffer and reading the float RGBA back; with 1
light, with 8 and with 64 (attenuated point lights).  Each is timed with
back-face culling where it is exact (closed mesh) and without, in turns
with clshade's frames; the faster is the headline.  Equal work is checked: the RMSE and max abs difference of its
image against clshade's frame are recorded.  Without moderngl or EGL the
peer is skipped and the record says why.

Also the Gouraud vs Phong ratio on the same frame, where pixels far outnumber
vertices (a 4k-triangle sphere filling most of the frame), with 1 and 8
lights (Blinn specular, clshade's default).  Whole frames use clshade's default rasterizer (the record names it).

Held frames: every frame is let go as soon as its numbers are taken, as a
user's loop lets the previous frame go.  A frame kept alive from an earlier
point holds arrays of the renderer's pool (clshade.arrays keeps four per
shape and dtype): with the last Phong/Gouraud/flat frame and VTK's
comparison frame still held, some of the Gouraud vs Phong frames got
fresh arrays and timed their page faults (8 lights: Gouraud frames of
10-12 and 16-22 ms in one run, raster 10 against 7 ms; ratio 1.94 where
a script making only those frames measured 2.6-2.7).

Repeats: 20 timed frames a side for every headline comparison (VTK, moderngl
at 1 and 8 lights) and for clshade's frames timed alone; 10 at 64 lights,
where a moderngl frame takes a second and the ratio's run-to-run spread was
already about 1%.  Medians of 10 moved the 1-light ratio by 22% between whole
runs."""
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


class VTKFrames:
    """The scene in a pyvista off-screen Plotter, set up as a VTK user who
    wants speed would: no antialiasing (pyvista's theme turns on 8x MSAA;
    clshade does none), back-face culling on where it is exact (a closed,
    consistently oriented mesh, the test clshade and the moderngl peer use:
    clshade skips those hidden back faces too; an open mesh shows its back
    faces, so there it stays off), the same triangles, vertex normals, camera, one positional
    scene light, the same material (Phong-style, specular power =
    shininess), smooth per-pixel shading.  Constructing it is the first
    frame's set-up; frame() is one explicit Render() plus the RGB readback
    (vtkWindowToImageFilter with re-render off, so that the readback draws
    nothing again); an observer counts the renders of every frame."""

    def __init__(self, scene, width, height):
        import copy

        import pyvista as pv
        import vtk
        _quiet_vtk()
        obj = scene.objects[0]
        mesh = obj.mesh
        verts = (obj.model[:3, :3] @ mesh.vertices.T).T + obj.model[:3, 3]
        normals = (np.linalg.inv(obj.model[:3, :3]).T @ mesh.vertex_normals.T).T
        faces = np.hstack([np.full((mesh.n_faces, 1), 3, np.int64), mesh.faces.astype(np.int64)]).ravel()
        light = scene.lights[0]
        mat = obj.material
        cam = scene.camera
        self.cull = moderngl_peer.front_winding(mesh, cam.view @ obj.model) is not None
        poly = pv.PolyData(verts, faces)
        poly.point_data["Normals"] = normals
        poly.point_data.active_normals_name = "Normals"
        theme = copy.deepcopy(pv.global_theme)
        theme.multi_samples = 0          # the window is made without MSAA
        theme.anti_aliasing = None
        p = pv.Plotter(off_screen=True, window_size=(width, height), lighting="none", theme=theme)
        p.disable_anti_aliasing()
        p.background_color = scene.background[:3]
        p.add_mesh(poly, color=mat.diffuse[:3], ambient=1.0, diffuse=1.0, specular=1.0,
                   specular_power=mat.shininess, smooth_shading=True, show_scalar_bar=False,
                   interpolation="phong", culling="back" if self.cull else None)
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
        self.renders = 0

        def count(*_):
            self.renders += 1
        p.ren_win.AddObserver("EndEvent", count)
        grab = vtk.vtkWindowToImageFilter()
        grab.SetInput(p.ren_win)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.ShouldRerenderOff()         # we Render() ourselves, once per frame
        self.plotter, self.grab, self.prop = p, grab, actor_prop
        self.renders_per_frame = []

    def frame(self):
        from vtk.util.numpy_support import vtk_to_numpy
        before = self.renders
        # pyvista's screenshot() returns the last image without drawing again
        # once nothing changed: render explicitly, then read the pixels back.
        self.plotter.ren_win.Render()
        self.grab.Modified()
        self.grab.Update()
        out = self.grab.GetOutput()
        w, h, _ = out.GetDimensions()
        self.renders_per_frame.append(self.renders - before)
        return vtk_to_numpy(out.GetPointData().GetScalars()).reshape(h, w, -1)[::-1]

    def settings(self) -> dict:
        rw = self.plotter.ren_win
        return {"multi_samples": int(rw.GetMultiSamples()), "anti_aliasing": self.plotter.renderer.GetUseFXAA(),
                "backface_culling": bool(self.prop.GetBackfaceCulling()), "interpolation": "phong",
                "readback": "vtkWindowToImageFilter, RGB, back buffer, ShouldRerender off",
                "gl_renderer": _vtk_gl_info(self.plotter)}

    def close(self):
        self.plotter.close()


def _uint8_difference(a, b) -> dict:
    """RMSE (in [0, 1] units) and the share of pixels differing by more than
    2/255 in any channel, between two uint8 RGB images of one size."""
    d = np.abs(a[..., :3].astype(np.int16) - b[..., :3].astype(np.int16))
    return {"rmse": float(np.sqrt(np.mean((d / 255.0) ** 2))),
            "pixels_differing_2_of_255": float(np.mean(d.max(axis=-1) > 2))}


def vtk_comparison(renderer, scene, width, height, repeats) -> tuple:
    """clshade's Phong frame (specular='phong', VTK's model) and VTK's of the
    same scene, timed in turns; both first frames; the image difference.
    clshade's first frame is a new Renderer's first render in this process
    (kernel build included; PoCL's on-disk cache may hold it from earlier
    suites); VTK's is a new Plotter through its first readback."""
    import clshade
    args = dict(shading="phong", specular="phong")
    t0 = time.perf_counter()
    fresh = clshade.Renderer(renderer.device)
    first_frame = fresh.render(scene, width, height, **args)
    clshade_first = time.perf_counter() - t0
    del fresh
    t0 = time.perf_counter()
    vtk = VTKFrames(scene, width, height)
    try:
        vtk.frame()
        vtk_first = time.perf_counter() - t0
        runs = common.interleaved(
            {"clshade": lambda: renderer.render(scene, width, height, **args), "vtk": vtk.frame}, repeats,
            warmup=1, seconds=lambda name, res, wall: res.timings["total"] if name == "clshade" else wall)
        settings = vtk.settings()
        renders = vtk.renders_per_frame[2:]          # the timed frames only
    finally:
        vtk.close()
    ct, frame = runs["clshade"]
    vt, img = runs["vtk"]
    out = {"clshade": common.spread(ct), "vtk": common.spread(vt),
           "clshade_first_s": clshade_first, "clshade_first_build_s": first_frame.timings["build"],
           "vtk_first_s": vtk_first, "vtk_settings": settings,
           "vtk_renders_per_frame": sorted(set(renders)),
           "image_vs_clshade": _uint8_difference(frame.to_uint8(encoding="linear"), img)}
    out["vs_vtk"] = out["vtk"]["median"] / out["clshade"]["median"]
    out["vs_vtk_first"] = vtk_first / clshade_first
    return out, frame, img


def clshade_frames(renderer, scene, width, height, repeats, shading, specular="phong"):
    """(median of each stage, spread of the frame time, last frame).  The VTK
    comparison uses specular='phong' (VTK's reflect-vector model), the
    moderngl one 'blinn'."""
    args = dict(shading=shading, specular=specular)
    renderer.render(scene, width, height, **args)          # warm-up (build)
    frames = common.user_loop(lambda: renderer.render(scene, width, height, **args), repeats)
    stages = {k: common.median([f.timings[k] for f in frames]) for k in frames[0].timings}
    stages["outside"] = common.median([common.outside_raster_and_shade(f.timings) for f in frames])
    return stages, common.spread([f.timings["total"] for f in frames]), frames[-1]


def clshade_frames_in_turns(renderer, scene, width, height, repeats, shadings, specular="blinn") -> dict:
    """clshade_frames for several shading modes of one scene, their frames
    made in turns (each mode's previous frame alive until its next, as in
    a user's loop): {shading: (median of each stage, spread of the frame
    time, last frame, each round's Frame.timings)}."""
    for shading in shadings:
        renderer.render(scene, width, height, shading=shading, specular=specular)     # warm-up (build)
    timings = {shading: [] for shading in shadings}
    last: dict = {}
    for _ in range(repeats):
        for shading in shadings:
            last[shading] = renderer.render(scene, width, height, shading=shading, specular=specular)
            timings[shading].append(dict(last[shading].timings))
    out = {}
    for shading, runs in timings.items():
        stages = {k: common.median([t[k] for t in runs]) for k in runs[0]}
        stages["outside"] = common.median([common.outside_raster_and_shade(t) for t in runs])
        out[shading] = (stages, common.spread([t["total"] for t in runs]), last[shading], runs)
    return out


def moderngl_comparison(renderer, scene, width, height, repeats, warmup=2) -> dict:
    """clshade's Blinn-Phong frame and moderngl's of the same scene, with and
    without back-face culling, timed in turns: times (n, median, IQR, min,
    max, samples), set-up and first frame, the image difference, and the
    ratio (moderngl's faster variant ÷ clshade: above 1 clshade is faster)."""
    args = dict(shading="phong", specular="blinn")
    variants, peers, firsts = {}, {}, {}
    # A context of its own for each comparison: once VTK has drawn through its
    # EGL context, an older moderngl context can no longer make programs.
    gl_ctx = moderngl_peer.create_context()
    try:
        for key, cull in (("cull_back_faces", True), ("no_culling", False)):
            t0 = time.perf_counter()
            try:
                peers[key] = moderngl_peer.PhongFrames(scene, width, height, cull_back_faces=cull, ctx=gl_ctx)
            except moderngl_peer.UnsupportedScene as exc:
                variants[key] = {"skipped": str(exc)}
                continue
            peers[key].frame()
            # set-up (program, buffers, vertex array, framebuffer) and the first frame
            firsts[key] = time.perf_counter() - t0
        calls = {"clshade": lambda: renderer.render(scene, width, height, **args)}
        calls.update({k: p.frame for k, p in peers.items()})
        timings = []          # every timed clshade frame's stages

        def seconds(name, res, wall):
            if name != "clshade":
                return wall
            timings.append(res.timings)
            return res.timings["total"]
        runs = common.interleaved(calls, repeats, warmup=max(warmup - 1, 1), seconds=seconds)
        times, frame = runs["clshade"]
        for key, peer in peers.items():
            ptimes, image = runs[key]
            image = image.copy()
            errors = common.image_errors(image, frame.color)
            raw = np.abs(image - frame.color)
            variants[key] = {**common.spread(ptimes), "setup_and_first_frame_s": firsts[key],
                             "front_face": peer.front_face, **{f"image_{k}": v for k, v in errors.items()},
                             "raw_max_abs": float(raw.max()),
                             "pixels_differing_1e-3": int(np.count_nonzero(raw.max(axis=-1) > 1e-3))}
    finally:
        for peer in peers.values():
            peer.release()
        gl_ctx.release()
    total = common.spread(times)
    out = {"lights": len(scene.lights), "clshade_s": total["median"], "clshade": total,
           "clshade_stages": {k: common.median([t[k] for t in timings]) for k in timings[0]}, "moderngl": variants}
    timed = {k: v for k, v in variants.items() if "median" in v}
    if timed:
        best = min(timed, key=lambda k: timed[k]["median"])
        out.update(moderngl_best=best, moderngl_s=timed[best]["median"],
                   vs_moderngl=timed[best]["median"] / total["median"])
    return out, frame


MODERNGL_LIGHTS = (1, 8, 64)
HEADLINE_REPEATS = 20       # timed frames a side in the full run
SLOW_PEER_REPEATS = 10      # at 64 lights (a moderngl frame takes about a second)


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
        width, height, repeats, sphere_res = 640, 360, 3, (224, 112)
    else:
        width, height, repeats, sphere_res = 1920, 1080, HEADLINE_REPEATS, common.SPHERE_520K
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
                row["covered_pixels"] = int(np.count_nonzero(frame.gbuffer.face_id >= 0))
            del frame           # let go at once: see the module's note on held frames
            bar.advance(f"{label} clshade {shading}")
        try:
            vt, vframe, img = vtk_comparison(ctx.renderer, scene, width, height, repeats)
            row.update(vtk=vt, vtk_first_s=vt["vtk_first_s"], vtk_frame_s=vt["vtk"]["median"],
                       vtk_gl_renderer=vt["vtk_settings"]["gl_renderer"], vs_vtk=vt["vs_vtk"],
                       vs_vtk_first=vt["vs_vtk_first"], clshade_first_s=vt["clshade_first_s"])
            images[label] = vframe.to_uint8(encoding="linear")[..., :3]
            images[label + "_vtk"] = img[..., :3]
            del vframe
        except Exception as exc:         # no OpenGL: say so, keep the rest
            row["vtk_error"] = f"{type(exc).__name__}: {exc}"
        bar.advance(f"{label} vtk")
        row["phong_over_gouraud"] = row["clshade_phong_s"] / row["clshade_gouraud_s"]
        row["moderngl_rows"] = []
        for n_lights in MODERNGL_LIGHTS:
            if "error" not in gl_record:
                lit = common.object_scene(mesh, kind=kind, lights=common.ring_lights(n_lights))
                try:
                    result, _ = moderngl_comparison(ctx.renderer, lit, width, height,
                                                    min(repeats, SLOW_PEER_REPEATS) if n_lights > 8 else repeats)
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
        # in turns (phong, gouraud, phong, ...): a ratio of two blocks timed one after the
        # other would carry whatever the machine did between them
        rounds = {}
        for shading, (stages, total, frame, runs) in clshade_frames_in_turns(
                ctx.renderer, gp_scene, width, height, repeats, ("phong", "gouraud"), specular="blinn").items():
            gp[shading] = stages
            gp[f"{shading}_frame"] = total
            rounds[shading] = runs
        gp["timed"] = "in turns"
        bar.advance(f"gouraud vs phong, {n_lights} light(s)")
        gp["covered_pixels"] = int(np.count_nonzero(frame.gbuffer.face_id >= 0))
        del frame
        # Phong's time over Gouraud's in each round (common.paired_ratios), then the ratio of the medians
        for part, key in (("frame", "total"), ("shade", "shade"), ("kernel", "kernel")):
            paired = common.paired_ratios([t[key] for t in rounds["phong"]], [t[key] for t in rounds["gouraud"]])
            gp[f"{part}_ratios"] = paired
            gp[f"{part}_ratio"] = paired["median"]
            gp[f"{part}_ratio_of_medians"] = gp["phong"][key] / gp["gouraud"][key]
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
