"""Suite 7, resources: peak resident memory of one big frame, the G-buffer's
bytes per pixel, and start-up (first frame with every compilation in it).

Each measurement runs in a fresh Python process (sys.executable), so that
peak RSS and first-build times are those of a new program, which imports
clshade plainly (no environment variable of clshade's or numpy's is set):
memory:   render one frame (Phong, float; 3840x2160, the 2M-triangle sphere)
          and report the peak resident set (VmHWM of /proc/self/status),
          and the RSS after `import clshade` and Renderer() for scale;
start-up: a fresh install, with empty caches: PoCL's kernel cache
          (POCL_CACHE_DIR) and numba's (NUMBA_CACHE_DIR) in new temporary
          folders, only to isolate the measurement from caches an earlier
          run filled; import, Renderer(), first Phong frame (its kernel build
          and its raster time, reported by the frame, with the rasterizer
          that made it: numba compiles on a thread of its own, and frames use
          the numpy rasterizer until it is ready), then a first Gouraud frame
          (another variant), then frames until one is rasterized by numba
          (the time from process start until then is the compilation's cost
          to a program, and the frame after it is timed); then a
          second process on the now filled caches (what every later program
          start sees); and in-process, the build time of a variant already
          built (0 by the cache).  Where numba is absent or clshade does not
          use it, the record says so.
          A process start is one sample of a noisy machine (a single later
          process measured 0.59 s in one hour and 1.12 s in another on the
          same 2 vCPUs), so the fresh install is measured COLD_RUNS times
          (each in new cache folders) and the later process LATER_RUNS times
          (on the last fresh install's caches): the records are the runs of
          median process-start-to-first-frame time, next to the spread of
          those times over all runs (startup_*_spread)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .. import common, rasterizers

NAME = "resources"
COLD_RUNS = 3           # fresh installs, each taking until numba has compiled (10-20 s here)
LATER_RUNS = 7
REPO = Path(__file__).resolve().parents[2]

MEMORY_SCRIPT = r"""
import json, resource, sys, time
def status_mb(field):
    with open('/proc/self/status') as fh:
        for line in fh:
            if line.startswith(field + ':'):
                return int(line.split()[1]) / 1024
    return None
def rss_mb():
    return status_mb('VmRSS')
import clshade
from clshade import shapes
from bench import common
w, h, theta, phi, device = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), sys.argv[5]
r = clshade.Renderer(device or None)
base = rss_mb()
mesh = shapes.sphere(1.0, theta, phi)
scene = common.object_scene(mesh, kind="sphere")
t0 = time.perf_counter()
frame = r.render(scene, w, h, shading="phong")
total = time.perf_counter() - t0
# VmHWM is this program's own peak; ru_maxrss would also count the parent's
# resident set at the fork that started it (Linux carries it over the exec)
peak = status_mb('VmHWM') or resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
gb = frame.gbuffer
# every plane a G-buffer holds: position and normal planes have the barycentric
# planes' shape and dtype, material id and depth the face ids' size (4 bytes a
# pixel); a Phong frame makes the first two on the device and leaves the material
# and depth planes to their first use (not touched here: the peak above is the frame's own)
gb_bytes = 3 * gb.face_id.nbytes + 3 * gb.bary_planes.nbytes
print(json.dumps({"width": w, "height": h, "triangles": int(mesh.n_faces), "rss_after_setup_mb": base,
                  "peak_rss_mb": peak, "frame_s": total, "timings": frame.timings,
                  "gbuffer_bytes": int(gb_bytes), "gbuffer_bytes_per_pixel": gb_bytes / (w * h),
                  "color_bytes_per_pixel": frame.color.nbytes / (w * h)}))
"""

STARTUP_SCRIPT = r"""
import json, sys, time
t0 = time.perf_counter()
import clshade
from clshade import shapes
from bench import common
t_import = time.perf_counter() - t0
numba_at_import = "numba" in sys.modules
device = sys.argv[1]
t1 = time.perf_counter()
r = clshade.Renderer(device or None)
t_renderer = time.perf_counter() - t1
scene = common.object_scene(shapes.sphere(1.0, 64, 32), kind="sphere")
t2 = time.perf_counter()
first = r.render(scene, 640, 360, shading="phong")
t_first = time.perf_counter() - t2
again = r.render(scene, 640, 360, shading="phong")
t3 = time.perf_counter()
other = r.render(scene, 640, 360, shading="gouraud")
t_other = time.perf_counter() - t3
# The compiled rasterizer compiles on a thread of its own (a fresh install)
# while frames use the numpy one: Phong frames until one is rasterized by it,
# then one more, timed.
frames_before = 0
last = again
while getattr(last.gbuffer, "rasterizer", "numba") != "numba" and time.perf_counter() - t0 < 120:
    last = r.render(scene, 640, 360, shading="phong")
    frames_before += 1
t_ready = time.perf_counter() - t0
ready = r.render(scene, 640, 360, shading="phong")
numba = sys.modules.get("numba")
print(json.dumps({"import_s": t_import, "renderer_s": t_renderer, "first_frame_s": t_first,
                  "first_frame_build_s": first.timings["build"], "first_frame_raster_s": first.timings["raster"],
                  "second_frame_raster_s": again.timings["raster"],
                  "numba_loaded_by_import": numba_at_import, "numba_loaded_by_first_frame": numba is not None,
                  "numba": getattr(numba, "__version__", None),
                  "second_frame_s": again.timings["total"],
                  "second_frame_build_s": again.timings["build"],
                  "other_variant_frame_s": t_other, "other_variant_build_s": other.timings["build"],
                  "process_start_to_first_frame_s": t_import + t_renderer + t_first,
                  "first_frame_rasterizer": getattr(first.gbuffer, "rasterizer", None),
                  "second_frame_rasterizer": getattr(again.gbuffer, "rasterizer", None),
                  "frames_before_compiled_raster": frames_before,
                  "process_start_to_compiled_raster_s": t_ready,
                  "compiled_raster_frame_s": ready.timings["total"],
                  "compiled_raster_frame_raster_s": ready.timings["raster"],
                  "compiled_raster_frame_rasterizer": getattr(ready.gbuffer, "rasterizer", None)}))
"""


def _python(script, args, env_extra=None, timeout=900):
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(env_extra or {})
    proc = subprocess.run([sys.executable, "-c", script, *map(str, args)], capture_output=True,
                          text=True, env=env, timeout=timeout, cwd=str(REPO))
    if proc.returncode != 0:
        raise RuntimeError(proc.stderr.strip()[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _python_or_error(script, args, env_extra=None) -> dict:
    try:
        return _python(script, args, env_extra)
    except Exception as exc:
        return {"error": str(exc)[-500:]}


def _median_run(runs: list) -> tuple:
    """(the run of median process-start-to-first-frame time, or the first
    error; common.spread of that time and of its parts over the runs that
    worked)."""
    good = sorted((r for r in runs if "process_start_to_first_frame_s" in r),
                  key=lambda r: r["process_start_to_first_frame_s"])
    if not good:
        return (runs[0] if runs else {"error": "not run"}), {}
    keys = ("process_start_to_first_frame_s", "import_s", "renderer_s", "first_frame_s", "first_frame_raster_s")
    spreads = {key: common.spread([r[key] for r in good if key in r]) for key in keys}
    spreads["failed_runs"] = len(runs) - len(good)
    return good[(len(good) - 1) // 2], spreads


def _device_arg(ctx) -> str:
    return ctx.device.name.strip()


def run(ctx) -> dict:
    bar = ctx.bar(4, NAME)
    device = _device_arg(ctx)
    if ctx.quick:
        mem_args = (1920, 1080, *common.SPHERE_520K)
    else:
        mem_args = (3840, 2160, *common.SPHERE_2M)
    out = {}
    out["memory"] = _python_or_error(MEMORY_SCRIPT, [*mem_args, device])
    bar.advance("memory")
    cold_runs, later_runs = (1, 3) if ctx.quick else (COLD_RUNS, LATER_RUNS)
    cold, later, numba_cache_files = [], [], None
    for k in range(cold_runs):
        with tempfile.TemporaryDirectory(prefix="clshade-pocl-cache-") as cache, \
                tempfile.TemporaryDirectory(prefix="clshade-numba-cache-") as numba_cache:
            # Fresh cache folders stand for a fresh install; they isolate the
            # measurement and are not something a user needs to set.
            env = {"POCL_CACHE_DIR": cache, "POCL_KERNEL_CACHE": "1", "NUMBA_CACHE_DIR": numba_cache}
            cold.append(_python_or_error(STARTUP_SCRIPT, [device], env))
            bar.advance(f"start-up, empty caches ({k + 1} of {cold_runs})", 1 if k + 1 == cold_runs else 0)
            if k + 1 < cold_runs:
                continue
            for _ in range(later_runs):
                later.append(_python_or_error(STARTUP_SCRIPT, [device], env))
            numba_cache_files = sum(1 for p in Path(numba_cache).rglob("*") if p.is_file())
    out["startup_cold"], out["startup_cold_spread"] = _median_run(cold)
    out["startup_warm_cache"], out["startup_warm_cache_spread"] = _median_run(later)
    out["numba_cache_files"] = numba_cache_files
    bar.advance("start-up, caches filled")
    # in-process: a variant already built
    from clshade import shapes
    scene = common.object_scene(shapes.sphere(1.0, 32, 16), kind="sphere")
    ctx.renderer.render(scene, 320, 180, shading="phong")
    again = [ctx.renderer.render(scene, 320, 180, shading="phong").timings["build"] for _ in range(3)]
    out["cached_variant_build_s"] = float(np.median(again))
    bar.advance("cached variant")
    bar.close()
    out["rasterizers"] = rasterizers.record()
    out["notes"] = ["start-up applies to PoCL's cache only where the platform is PoCL; other platforms "
                    "have their own binary caches",
                    "POCL_CACHE_DIR and NUMBA_CACHE_DIR point at new temporary folders for the start-up "
                    "processes only, to isolate the measurement (a fresh install has empty caches); the "
                    "memory process and every other suite set neither"]
    if ctx.quick:
        out["size_note"] = ("quick run: memory measured on a 1920x1080 frame of a 520k-triangle sphere "
                            "instead of 3840x2160 and 2M")
    return out
