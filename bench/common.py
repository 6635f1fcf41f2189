"""What every suite shares: the environment record, timing, scenes, image metrics.

Timing rules (the same in every suite):
- warm-up runs are made first and never counted (kernel builds, caches);
- a reported time is the median of the repeated runs that follow, with its
  spread: n, the interquartile range, min and max, and every raw sample
  (common.spread), so a reader can recompute any statistic;
- where clshade and a peer are compared, their runs are interleaved
  (common.interleaved: one of each in turn, the order rotating), so that a
  burst of load from elsewhere hits both sides alike instead of one block;
- frame times are wall clock (time.perf_counter around Renderer.render and
  its per-stage timings); kernel times are device time from OpenCL profiling
  events (the queue of a Renderer has profiling enabled).
"""
from __future__ import annotations

import datetime
import os
import platform
import statistics
import sys
import time

import numpy as np
import pyopencl as cl

import clshade
from clshade import shapes, transforms


# -- environment --------------------------------------------------------------
def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment(device, argv=None, quick=False) -> dict:
    """The record every suite carries: device, driver, host and versions."""
    import pyvista
    try:
        import vtk
        vtk_version = vtk.vtkVersion.GetVTKVersion()
    except Exception:              # pragma: no cover - vtk comes with pyvista
        vtk_version = None
    plat = device.platform
    return {
        "device": device.name.strip(),
        "device_type": cl.device_type.to_string(device.type),
        "compute_units": int(device.max_compute_units),
        "global_mem_bytes": int(device.global_mem_size),
        "platform": plat.name.strip(),
        "platform_version": plat.version.strip(),     # PoCL puts its version and LLVM's here
        "driver_version": device.driver_version.strip(),
        "opencl_version": device.version.strip(),
        "fp64": bool(device.double_fp_config),
        "cpu_model": cpu_model(),
        "cpu_count": os.cpu_count(),
        "os": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numpy_madvise_hugepage": os.environ.get("NUMPY_MADVISE_HUGEPAGE"),
        "pyopencl": cl.VERSION_TEXT,
        "pyvista": pyvista.__version__,
        "vtk": vtk_version,
        "clshade": getattr(clshade, "__version__", "?"),
        "command_line": " ".join(["python -m bench"] + list(sys.argv[1:] if argv is None else argv)),
        "quick": bool(quick),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    }


def bench_devices(names=None) -> list:
    """The devices --device names (substrings; None or "all": every device
    found but simulators, whose timings mean nothing)."""
    from clshade.device import all_devices, find_device, is_simulator
    if not names or list(names) == ["all"]:
        return [d for d in all_devices() if not is_simulator(d)]
    return [find_device(n) for n in names]


def device_slug(device) -> str:
    """File-name form of a device: platform and device name, lower case."""
    plat = device.platform.name.lower()
    plat = "pocl" if "portable computing language" in plat else plat.split()[0]
    text = f"{plat}-{device.name}".lower()
    out = "".join(c if c.isalnum() else "-" for c in text)
    while "--" in out:
        out = out.replace("--", "-")
    return out.strip("-")


# -- timing --------------------------------------------------------------------
def median(values):
    values = [v for v in values if v is not None]
    return float(statistics.median(values)) if values else None


def spread(values) -> dict:
    """n, median, interquartile range (q3 - q1), q1, q3, min, max and the raw
    samples (in the order taken) of timings: what every record carries next
    to its median."""
    values = [float(v) for v in values if v is not None]
    if not values:
        return {"n": 0, "median": None, "iqr": None, "q1": None, "q3": None, "min": None, "max": None,
                "samples": []}
    q1, q3 = (float(q) for q in np.percentile(values, [25, 75]))
    return {"n": len(values), "median": float(statistics.median(values)), "iqr": q3 - q1,
            "q1": q1, "q3": q3, "min": min(values), "max": max(values), "samples": values}


def paired_ratios(numerators, denominators) -> dict:
    """spread() of numerators[i] / denominators[i]: the ratio of two things
    timed in turns, round by round (one sample of each per round).  Its
    median is the comparison the suites report: a host that changes speed
    between rounds moves both times of a round together, where the ratio
    of the two medians ranks them by which rounds fell in a slow phase (a
    specialise run whose host changed speed from round to round, uber
    frames of 10.7 to 16.4 ms, gave 1.23x as the ratio of the medians and
    1.40x as the median of the rounds' ratios).
    Also rounds and below_one, the rounds whose ratio was below 1."""
    a = np.asarray([float(v) for v in numerators], dtype=np.float64)
    b = np.asarray([float(v) for v in denominators], dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"paired_ratios: {a.size} numerators for {b.size} denominators")
    ratios = a / b
    return {**spread(ratios), "rounds": int(ratios.size), "below_one": int(np.count_nonzero(ratios < 1.0))}


def stage_spread(frames, keys=None) -> dict:
    """spread() of each Frame.timings key over frames."""
    keys = keys or frames[0].timings
    return {k: spread([f.timings[k] for f in frames]) for k in keys}


def outside_raster_and_shade(timings: dict) -> float:
    """A frame's time that is neither rasterization nor shading: plan, kernel
    look-up, tile lists, buffer set-up (upload), readback (download)."""
    return timings["total"] - timings["raster"] - timings["shade"]


def timed(fn, repeats: int, warmup: int = 1):
    """Run fn warmup times (discarded), then repeats times; returns (list of
    wall seconds, last result)."""
    result = None
    for _ in range(warmup):
        result = fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t0)
    return times, result


def interleaved(fns: dict, repeats: int, warmup: int = 1, seconds=None):
    """Time several functions in turns: warm each up (discarded), then
    `repeats` rounds of one call of each, the order rotating by one every
    round so that none always runs first.  seconds(name, result, wall) may
    replace a call's wall time with its own measure (a frame's
    timings['total']).  Returns {name: (list of seconds, last result)}."""
    names = list(fns)
    last = {}
    for name in names:
        for _ in range(warmup):
            last[name] = fns[name]()
    times = {name: [] for name in names}
    for r in range(repeats):
        k = r % len(names)
        for name in names[k:] + names[:k]:
            t0 = time.perf_counter()
            result = fns[name]()
            wall = time.perf_counter() - t0
            times[name].append(seconds(name, result, wall) if seconds else wall)
            last[name] = result
    return {name: (times[name], last.get(name)) for name in names}


class _Timings:
    """What user_loop keeps of a frame once the next one is made: its timings."""
    __slots__ = ("timings",)

    def __init__(self, timings):
        self.timings = dict(timings)


def user_loop(render, repeats: int) -> list:
    """repeats frames of render() made as a user's loop makes them
    (`frame = renderer.render(...)`): only the latest frame and the one being
    made are alive, so the renderer reuses its arrays as it would for that
    user (a list of every frame would keep them all and time fresh
    allocations instead).  Returns one entry per frame with its .timings;
    the last entry is the last frame itself."""
    out, frame = [], None
    for _ in range(repeats):
        frame = render()
        out.append(_Timings(frame.timings))
    if out:
        out[-1] = frame
    return out


def event_seconds(event) -> float:
    return (event.profile.end - event.profile.start) * 1e-9


class KernelTimer(clshade.Renderer):
    """A Renderer that, when asked, enqueues each lighting kernel of a render
    `repeats` more times with exactly the arguments the render set, and keeps
    the profiling events of those extra runs.  This times the kernel alone,
    repeatedly, on the render's own G-buffer, with no second rasterization.

    It hooks Renderer.enqueue, the one place a frame's kernels are
    enqueued.  If that hook is gone, `supported` is False and suites fall
    back to the 'kernel' timing of repeated renders."""

    def __init__(self, device=None, **renderer_args):
        super().__init__(device, **renderer_args)
        self.repeats = 0
        self.log: dict = {}
        self.supported = hasattr(clshade.Renderer, "enqueue")
        self.last_spread: dict = spread([])     # of the last kernel_seconds: n, IQR of one pass

    def enqueue(self, kernel, n, args, events=None):     # noqa: D401 - hook
        first = super().enqueue(kernel, n, args, events)
        # lighting kernels, as Frame.timings["kernel"]
        if self.repeats:
            extra = []
            for _ in range(self.repeats):
                super().enqueue(kernel, n, args, extra)
            self.log.setdefault(kernel.function_name, []).append(extra)
        return first

    def kernel_seconds(self, scene, width, height, repeats, **render_args):
        """(median device seconds of one shading pass, per-kernel medians, frame).

        A warm-up render first (kernel build); then one render with the
        kernels enqueued 1 + repeats times, the first of which is not counted."""
        self.render(scene, width, height, **render_args)
        self.log = {}
        self.repeats = repeats
        try:
            frame = self.render(scene, width, height, **render_args)
            self.queue.finish()
        finally:
            self.repeats = 0
        per_kernel = {}
        for name, runs in self.log.items():
            per_kernel[name] = median([event_seconds(e) for batch in runs for e in batch])
        if per_kernel and all(len(b) == repeats for runs in self.log.values() for b in runs):
            # one pass = repeat i of every kernel of the frame
            passes = [sum(event_seconds(batch[i]) for runs in self.log.values() for batch in runs)
                      for i in range(repeats)]
            self.last_spread = spread(passes)
            return sum(per_kernel.values()), per_kernel, frame, "profiling events, kernel re-enqueued on the frame's G-buffer"
        # fallback: the 'kernel' timing of repeated renders
        times = []
        for _ in range(repeats):
            frame = self.render(scene, width, height, **render_args)
            times.append(frame.timings["kernel"])
        self.last_spread = spread(times)
        return median(times), {}, frame, "profiling events of repeated renders"


# -- scenes ---------------------------------------------------------------------
# UV sphere resolutions (theta, phi) of the issue-12 targets, by triangle count.
SPHERE_4K = (64, 32)          # 3,840 triangles
SPHERE_520K = (722, 361)      # 518,396 triangles
SPHERE_2M = (1416, 708)       # 1,999,392 triangles

SHINY = clshade.Material(ambient=(0.2, 0.2, 0.2), diffuse=(0.8, 0.3, 0.1), specular=(1, 1, 1), shininess=80)


def key_light():
    return clshade.PointLight((3.0, 4.0, 5.0), ambient=(0.15, 0.15, 0.15), diffuse=(0.9, 0.9, 0.9),
                              specular=(1, 1, 1))


def ring_lights(n: int):
    """n point lights with attenuation on an arc in front of the object
    (n = 1: the key light): the multi-light frames of the end-to-end suite.
    Colours scale with 1/sqrt(n) so that the sum stays in range."""
    if n == 1:
        return [key_light()]
    scale = 1.0 / np.sqrt(n)
    return [clshade.PointLight((4.0 * np.cos(a), 3.0 * np.sin(a), 4.0), ambient=(0.15 * scale,) * 3,
                               diffuse=(0.9 * scale,) * 3, specular=(scale,) * 3, attenuation=(1.0, 0.05, 0.01))
            for a in np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)]


def specular_only(material: clshade.Material) -> clshade.Material:
    """The same material with ambient and diffuse reflectivity 0 (alpha kept):
    the lighting is linear in ka, kd, ks, so a render with it is exactly the
    specular term of the same shading mode."""
    return clshade.Material(ambient=(0, 0, 0, 1), diffuse=(0, 0, 0, material.diffuse[3]),
                            specular=material.specular, shininess=material.shininess)


def torus_analytic_normals(mesh: clshade.Mesh, ring_radius=1.0) -> clshade.Mesh:
    """The torus mesh (around z) with exact normals: p minus its nearest ring point."""
    p = mesh.vertices
    rho = np.linalg.norm(p[:, :2], axis=1)
    ring = np.zeros_like(p)
    ring[:, :2] = p[:, :2] * (ring_radius / np.where(rho > 0, rho, 1.0))[:, None]
    return clshade.Mesh(p, mesh.faces, vertex_normals=p - ring)


def object_scene(mesh, material=SHINY, kind="sphere", lights=None) -> clshade.Scene:
    """One object in front of the camera, the key light: the accuracy and
    end-to-end scenes.  Torus and bundled meshes are tilted to show depth."""
    if kind == "torus":
        model = transforms.rotation(-60, (1, 0, 0))
        eye = (0, 0, 3.4)
    elif kind == "mesh":
        model = transforms.rotation(-50, (1, 0, 0)) @ transforms.rotation(20, (0, 0, 1))
        eye = (0, 0, 2.0)
    else:
        model = None
        eye = (0, 0, 2.8)
    camera = clshade.Camera.look_at(eye=eye, at=(0, 0, 0), up=(0, 1, 0), fov_y=45)
    return clshade.Scene([clshade.Object(mesh, material, model)], lights or [key_light()], camera,
                         background=(0.0, 0.0, 0.0, 1.0))


def screen_filling_scene(n_lights: int, theta=256, phi=128) -> clshade.Scene:
    """A sphere close enough to cover every pixel of a 16:9 frame (the
    throughput G-buffer: all pixels lit), with n_lights point lights spread
    over a hemisphere in front of it."""
    rng = np.random.default_rng(7)
    lights = []
    for k in range(n_lights):
        d = rng.normal(size=3)
        d[2] = abs(d[2]) + 0.3
        d = d / np.linalg.norm(d) * 4.0
        lights.append(clshade.PointLight(tuple(d), ambient=(0.02, 0.02, 0.02),
                                         diffuse=(0.6 / np.sqrt(n_lights),) * 3,
                                         specular=(0.5 / np.sqrt(n_lights),) * 3,
                                         attenuation=(1.0, 0.05, 0.01)))
    camera = clshade.Camera.look_at(eye=(0, 0, 1.3), at=(0, 0, 0), up=(0, 1, 0), fov_y=45, near=0.05)
    return clshade.Scene([clshade.Object(shapes.sphere(1.0, theta, phi), SHINY)], lights, camera)


# -- image metrics ----------------------------------------------------------------
def luminance(rgb: np.ndarray) -> np.ndarray:
    return rgb[..., 0] * 0.2126 + rgb[..., 1] * 0.7152 + rgb[..., 2] * 0.0722


def image_errors(test: np.ndarray, ref: np.ndarray, mask=None) -> dict:
    """Errors of a test frame against the reference, on displayed values (RGB
    clamped to [0, 1], the range a PNG keeps): RMSE, max abs, PSNR (peak 1);
    over the pixels of mask only when one is given (pixels: their count)."""
    a = np.clip(np.asarray(test, np.float64)[..., :3], 0, 1)
    b = np.clip(np.asarray(ref, np.float64)[..., :3], 0, 1)
    d = a - b
    if mask is not None:
        d = d[mask]
        if d.size == 0:
            return {"rmse": None, "max_abs": None, "psnr_db": None, "pixels": 0}
    mse = float(np.mean(d * d))
    return {"rmse": float(np.sqrt(mse)), "max_abs": float(np.max(np.abs(d))),
            "psnr_db": float(10 * np.log10(1.0 / mse)) if mse > 0 else float("inf"), "pixels": int(d.size // 3)}


def edge_pixels(cover: np.ndarray) -> np.ndarray:
    """Pixels on either side of a coverage boundary (4-neighbourhood): the
    silhouette band of a reference that has no sub-pixel coverage."""
    edge = np.zeros_like(cover, bool)
    for axis in (0, 1):
        diff = np.diff(cover.astype(np.int8), axis=axis) != 0
        lo = [slice(None)] * 2
        hi = [slice(None)] * 2
        lo[axis], hi[axis] = slice(0, -1), slice(1, None)
        edge[tuple(lo)] |= diff
        edge[tuple(hi)] |= diff
    return edge


def specular_difference(test_spec: np.ndarray, ref_spec: np.ndarray) -> dict:
    """Per-pixel highlight loss and gain of a specular-only image against the
    reference's, as shares of the reference's highlight energy (summed
    luminance): lost = sum max(ref - test, 0) / E_ref, gained = sum max(test
    - ref, 0) / E_ref.  Neither can go negative, and a highlight moved
    elsewhere counts as lost where it was and gained where it went, instead
    of cancelling as a difference of totals does."""
    t = luminance(np.asarray(test_spec, np.float64)[..., :3])
    r = luminance(np.asarray(ref_spec, np.float64)[..., :3])
    energy = float(np.sum(r))
    if energy <= 0:
        return {"lost": None, "gained": None}
    return {"lost": float(np.sum(np.maximum(r - t, 0))) / energy,
            "gained": float(np.sum(np.maximum(t - r, 0))) / energy}


def highlight_energy(spec_rgb: np.ndarray) -> float:
    """Energy of a specular-only image: the sum of its (unclamped) luminance."""
    return float(np.sum(luminance(np.asarray(spec_rgb, np.float64)[..., :3])))
