"""Suite 2, throughput: the per-pixel kernel on a fully covered G-buffer with
1, 8 and 64 point lights, and its peers in the same run.

Kernel time: OpenCL profiling events of shade_pixels re-enqueued on a
relit G-buffer (bench.common.KernelTimer), median of the repeats after a
warm-up.  Relit, so that the kernel reads the position and normal planes,
the input the peers get (a new frame's kernel, shade_barycentrics,
interpolates them from the barycentrics itself).  Peers: numpy float32 (bench/peers/numpy_shade.py; for scale, not
a headline), C/OpenMP (bench/peers/shade.c, three builds, their runs
interleaved; the headline is against the fastest, `c_best`), and the
roofline (bench/peers/roofline.py): the copy bandwidth and the FMA compute
peak, with the kernel's estimated arithmetic intensity placing it between
them.  Every peer's image is checked against the kernel's (max abs
difference recorded)."""
from __future__ import annotations

import numpy as np

from .. import common
from ..peers import numpy_shade, roofline
from ..peers import c_shade
from ..peers import packing as peer_packing

NAME = "throughput"
LIGHTS = (1, 8, 64)


def _packed(scene):
    return peer_packing.pack(scene)


def _time_peer(fn, repeats, warmup=1, record=None, key=None):
    """(median seconds, last output); the spread goes to record[key + '_spread']."""
    times, out = common.timed(fn, repeats, warmup)
    if record is not None:
        record[f"{key}_spread"] = common.spread(times)
    return common.median(times), out


def run(ctx) -> dict:
    width, height = (640, 360) if ctx.quick else (1920, 1080)
    n = width * height
    repeats = 3 if ctx.quick else 10
    notes = []
    c_builds = {}
    cc = c_shade.compiler()
    if cc is None:
        notes.append("C/OpenMP peer skipped: no C compiler found (set CC or install gcc/clang)")
    elif ctx.renderer.device.type & 2:       # CL_DEVICE_TYPE_CPU: the same machine, a fair limit
        for build in c_shade.BUILDS:
            try:
                c_builds[build] = c_shade.CShade(build)
            except RuntimeError as exc:
                notes.append(f"C peer {build} skipped: {exc}")
    else:
        # The C code runs on the host CPU, not this device: still measured, as the host's limit.
        notes.append("device is not a CPU: the C/OpenMP peer runs on the host CPU, for scale only")
        for build in c_shade.BUILDS:
            try:
                c_builds[build] = c_shade.CShade(build)
            except RuntimeError as exc:
                notes.append(f"C peer {build} skipped: {exc}")
    precisions = ("float", "fast")
    bar = ctx.bar(len(LIGHTS) * (len(precisions) + 1 + len(c_builds)) + 1, NAME)
    rows = []
    for n_lights in LIGHTS:
        scene = common.screen_filling_scene(n_lights)
        lights, products, materials = _packed(scene)
        row = {"lights": n_lights, "width": width, "height": height, "pixels": n}
        for precision in precisions:
            planes = ctx.renderer.render(scene, width, height, shading="phong", precision=precision).gbuffer
            planes.position_planes            # made on the host now, not in the timed frames
            t, per_kernel, frame, method = ctx.renderer.kernel_seconds(
                scene, width, height, repeats, shading="phong", precision=precision, gbuffer=planes)
            key = "kernel" if precision == "float" else "kernel_fast"
            row[f"{key}_s"] = t
            row[f"{key}_spread"] = ctx.renderer.last_spread
            row[f"{key}_frame_s"] = frame.timings["total"]
            row["kernel_timing"] = method
            if precision == "float":
                kernel_color = frame.color.reshape(-1, 4)
                gb = frame.gbuffer
                row["covered_fraction"] = float(np.mean(gb.face_id >= 0))
            bar.advance(f"{n_lights} lights, kernel {precision}")
        pos = np.ascontiguousarray(gb.position_planes, np.float32).reshape(3, -1)
        nrm = np.ascontiguousarray(gb.normal_planes, np.float32).reshape(3, -1)
        mat = np.ascontiguousarray(gb.material_id, np.int32).reshape(-1)
        bg = scene.background
        # numpy: on all pixels while that stays a few seconds a run, else on a
        # leading slice of them (time scaled by pixels; recorded).
        n_np = n if n * n_lights <= 16_000_000 else max(16_000_000 // n_lights, 1)
        t_np, out_np = _time_peer(lambda: numpy_shade.shade(pos[:, :n_np], nrm[:, :n_np], mat[:n_np],
                                                             lights, products, materials, bg),
                                  repeats=2 if n_np < n else max(repeats - 2, 1), record=row, key="numpy")
        row["numpy_s"] = t_np * n / n_np
        row["numpy_pixels_measured"] = n_np
        row["numpy_max_abs_diff"] = float(np.max(np.abs(out_np - kernel_color[:n_np])))
        bar.advance(f"{n_lights} lights, numpy")
        if c_builds:
            outs = {b: np.empty((n, 4), np.float32) for b in c_builds}
            calls = {b: (lambda b=b, cfn=cfn: cfn(pos, nrm, mat, lights, products, materials, bg, outs[b]))
                     for b, cfn in c_builds.items()}
            # the builds in turns, so that load from elsewhere hits each alike
            for build, (times, _) in common.interleaved(calls, repeats, warmup=1).items():
                row[f"{build}_spread"] = common.spread(times)
                row[f"{build}_s"] = common.median(times)
                row[f"{build}_max_abs_diff"] = float(np.max(np.abs(outs[build] - kernel_color)))
            best = min(c_builds, key=lambda b: row[f"{b}_s"])
            row.update(c_best=best, c_best_s=row[f"{best}_s"], c_best_spread=row[f"{best}_spread"])
            bar.advance(f"{n_lights} lights, C builds", steps=len(c_builds))
        rows.append(row)
    roof = roofline.measure(ctx.renderer.context, ctx.renderer.queue, n, repeats=repeats + 2)
    peak = roofline.compute_peak(ctx.renderer.context, ctx.renderer.queue, repeats=repeats)
    host_bw = roofline.host_copy_bandwidth(roofline.shading_bytes(n) // 2)
    bar.advance("roofline: copy bandwidth and FMA peak")
    bar.close()
    moved = roofline.shading_bytes(n)
    for row in rows:
        t = row["kernel_s"]
        L = row["lights"]
        row["mpix_per_s"] = n / t / 1e6
        row["mpix_light_per_s"] = n * L / t / 1e6
        row["fast_mpix_light_per_s"] = n * L / row["kernel_fast_s"] / 1e6
        row["bytes_moved"] = moved
        row["achieved_bytes_per_s"] = moved / t
        # bandwidth alone: meaningful only for a memory-bound kernel (kept for the issue-7 target)
        row["vs_roofline"] = moved / t / roof["roofline_bytes_per_s"]
        row["flops_estimate"] = roofline.kernel_flops(n, L)
        row["intensity_flop_per_byte"] = row["flops_estimate"] / moved
        row["achieved_flops_per_s"] = row["flops_estimate"] / t
        row["attainable_flops_per_s"] = roofline.attainable(row["intensity_flop_per_byte"], peak["flops_per_s"],
                                                            roof["roofline_bytes_per_s"])
        row["bound_by"] = ("compute" if row["attainable_flops_per_s"] >= peak["flops_per_s"] else "memory")
        row["vs_attainable"] = row["achieved_flops_per_s"] / row["attainable_flops_per_s"]
        if "c_best_s" in row:
            row["vs_c_best"] = row["c_best_s"] / t
        row["vs_numpy"] = row["numpy_s"] / t
        for build in c_builds:
            row[f"vs_{build}"] = row[f"{build}_s"] / t
            row[f"fast_vs_{build}"] = row[f"{build}_s"] / row["kernel_fast_s"]
    return {
        "size": [width, height],
        "size_note": "quick run: 640x360 G-buffer instead of 1920x1080" if ctx.quick else "",
        "repeats": repeats, "warmup": 1,
        "scene": "UV sphere 256x128 (64k triangles) seen from 0.3 above its surface: every pixel covered; "
                 "point lights with attenuation spread in front; Blinn-Phong, shininess 80",
        "rows": rows,
        "roofline": roof,
        "compute_peak": peak,
        "flops_model": {"per_pixel": roofline.FLOPS_PER_PIXEL, "per_pixel_light": roofline.FLOPS_PER_PIXEL_LIGHT,
                        "method": "estimate: operations counted by hand in kernels/lighting.h "
                                  "(bench/peers/roofline.py)"},
        "host_copy_bytes_per_s": host_bw,
        "c_peer": {b: {"flags": c.flags, "compiler": c.compiler, "threads": c.threads, "label": c.label,
                       "vectorized_loops": c.vectorized_loops, "hot_loop_vectorized": c.hot_loop_vectorized,
                       "vectorizer_report": c.vector_report}
                   for b, c in c_builds.items()},
        "notes": notes,
    }
