"""The renderer: a frame as a sequence of stages, host rasterizer then OpenCL shading.

``Renderer.render`` runs, each stage timing itself (Frame.timings):

1. plan: validate every setting once (clshade.settings), plan the frame
   (clshade.plan), check that it fits and that a given G-buffer matches;
2. build: the shading mode's kernels (clshade.shading.MODES);
3. raster: the eye-space geometry and the G-buffer the mode needs;
4. tiles: the lights packed and, for tiled plans, the per-tile light lists;
   the shadow maps, started on a thread of their own before the build and
   the raster (clshade.shadows.make_maps), are waited for here;
5. upload, shade: the mode's buffers, then its kernels;
6. download: the colour image.
"""
from __future__ import annotations

import dataclasses
import threading
import time
from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pyopencl as cl

from . import abi, antialias, packing
from . import outline as _outline
from . import validate as v
from .culling import object_spheres
from .device import describe, find_device
from .errors import ValidationError
from .frame import Frame  # noqa: F401 - Frame is part of this module's interface
from .geometry import eye_space_geometry
from .memory import DeviceMemory
from .normals import unit_rows
from .plan import Feature, Plan, make_plan
from .programs import ProgramCache, build_options
from .raster import GBuffer, rasterize
from .scene import Scene
from .settings import (DEFAULT_RASTERIZER, PRECISIONS, SHADINGS, SPECULAR_MODELS, VIEWERS,  # noqa: F401
                       FrameSettings, check_rasterizer, frame_settings)
from .shading import MODES, FrameJob, Launch, frame_lighting, lighting_args
from .shadows import ShadowCache, make_maps
from .target import LAUNCH_MULTIPLE, Target

#: Bytes per pixel a frame holds at once, in units of the real type's size:
#: G-buffer planes (position, normal, barycentrics: 9), colour (4) on host and
#: device, plus face id, material id and depth (4-byte each) on both sides.
_REALS_PER_PIXEL = 9 * 2 + 4 * 2
_BYTES_PER_PIXEL_FIXED = 3 * 4 * 2
#: Rasterizer working set per pixel (fragments, keys, float64 attributes).
_RASTER_BYTES_PER_PIXEL = 200
real_dtype = abi.real_dtype


def _launch_size(n: int) -> int:
    """Global work size for n items: a multiple of 64 (LAUNCH_MULTIPLE), so
    the device can pick full work-groups, and so can a target's work-group
    size, a divisor of it (kernels clamp or guard the excess)."""
    m = LAUNCH_MULTIPLE
    return ((max(n, 1) + m - 1) // m) * m


class _Stopwatch:
    """Seconds per stage of one frame, each stage recording its own."""

    def __init__(self):
        self.start = time.perf_counter()
        self.timings: dict = {}

    @contextmanager
    def stage(self, name: str):
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timings[name] = time.perf_counter() - t0


def _event_seconds(events) -> float:
    """Device time of OpenCL profiling events, seconds."""
    return sum((e.profile.end - e.profile.start) * 1e-9 for e in events)


def _scene_and_size(scene, width, height) -> tuple[int, int]:
    """(width, height) as ints, once scene is known to be a Scene and the size valid."""
    if not isinstance(scene, Scene):
        raise ValidationError(f"scene: expected a clshade.Scene, got {type(scene).__name__}")
    return v.image_size(width, height)


def check_float_range(scene: Scene, precision: str, spheres=None) -> None:
    """Raise ValidationError where the float32 lighting would overflow: an
    object reaching beyond +-MAX_COORDINATE in eye space (distances squared
    would be Inf), or, for precision='fast', an attenuation denominator beyond
    float32 (clshade.packing.check_fast_attenuation).  spheres: the scene's
    object_spheres where the caller has them (None: made here)."""
    if spheres is None:
        spheres = object_spheres(scene)
    reach = np.linalg.norm(spheres[:, :3], axis=1) + spheres[:, 3]
    for i, r in enumerate(reach):
        if not r <= v.MAX_COORDINATE:
            raise ValidationError(f"objects[{i}]: reaches {r:.3g} from the eye, beyond +-{v.MAX_COORDINATE:g} "
                                  "(the float lighting squares distances); scale the scene down")
    if precision == "fast":
        packing.check_fast_attenuation(scene.lights, scene.camera.view, spheres[:, :3], spheres[:, 3])


class GeometryKey:
    """What a G-buffer shows, as Renderer.render records it on the G-buffers
    it makes (GBuffer.made_from): the camera, and per object its mesh and
    model matrix.  Not the rasterizer, nor materials and lights, which leave
    the G-buffer as it is (apart from material ids, which check_gbuffer
    checks).  Meshes compare by identity first and by content digest
    (Mesh.digest, computed once per mesh) only when they are different
    objects, so a relit frame pays nothing for the check."""

    def __init__(self, scene: Scene):
        self.camera = scene.camera
        self.meshes = tuple(o.mesh for o in scene.objects)
        self.models = tuple(o.model.tobytes() for o in scene.objects)

    def __getstate__(self):
        # pickled with digests, not the meshes themselves
        return dict(self.__dict__, meshes=tuple(_digest(m) for m in self.meshes))

    def mismatch(self, scene: Scene) -> str | None:
        """None when scene shows what this key recorded, else what differs, in words."""
        if self.camera != scene.camera:
            return "another camera"
        if len(self.meshes) != len(scene.objects):
            return f"{len(self.meshes)} objects, this scene has {len(scene.objects)}"
        for i, (mesh, model, obj) in enumerate(zip(self.meshes, self.models, scene.objects)):
            if mesh is not obj.mesh and _digest(mesh) != obj.mesh.digest:
                return f"another mesh for objects[{i}]"
            if model != obj.model.tobytes():
                return f"another model matrix for objects[{i}]"
        return None


def _digest(mesh) -> bytes:
    return mesh if isinstance(mesh, bytes) else mesh.digest


def _with_antialiasing(plan: Plan, samples: int, width: int, height: int, precision: str) -> Plan:
    """plan with its antialiasing line (samples already checked; width x height: the frame's size)."""
    line = Feature("antialiasing", int(samples) > 1, antialias.reason(int(samples), width, height, precision))
    return dataclasses.replace(plan, features=plan.features + (line,))


def check_gbuffer(gbuffer, scene: Scene, width: int, height: int, real) -> None:
    """Raise ValidationError unless gbuffer (None: rasterize) can be relit as
    a width x height frame of scene in the real dtype: its size and dtype;
    for a G-buffer render() made, its material ids and the camera and
    geometry it was made from (GeometryKey); for any other, every array it
    holds (GBuffer.check_arrays: dtypes, shapes, face and material ids in
    range, finite planes).  Arrays of a render()-made G-buffer changed in
    place afterwards are not checked again."""
    if gbuffer is None:
        return
    if not isinstance(gbuffer, GBuffer):
        raise ValidationError(f"gbuffer: expected a clshade.GBuffer, got {type(gbuffer).__name__}")
    made = getattr(gbuffer, "made_from", None)
    if made is None:
        # made outside render() (by hand, or by clshade.raster.rasterize): nothing records what it
        # shows, and the kernels index face data by its ids unchecked, so its arrays are checked
        gbuffer.check_arrays(sum(len(o.mesh.faces) for o in scene.objects), len(scene.objects))
    if gbuffer.face_id.shape != (height, width) or gbuffer.dtype != real:
        raise ValidationError(f"gbuffer: expected a {width}x{height} {np.dtype(real).name} G-buffer, got "
                              f"{gbuffer.width}x{gbuffer.height} {gbuffer.dtype}")
    if made is None:
        return
    if gbuffer.material_id.max(initial=-1) >= len(scene.objects):
        raise ValidationError("gbuffer: its material ids do not fit this scene's objects")
    mismatch = made.mismatch(scene)
    if mismatch is not None:
        raise ValidationError(f"gbuffer: it was made from {mismatch}; a G-buffer can be "
                              "relit only with the camera and geometry it shows (new lights or "
                              "materials); render without gbuffer= instead")


def _face_ids(face_id) -> np.ndarray:
    """face_id as (P,) int32: integers in [-1, 2^31), else ValidationError
    (a float id would be truncated, a huge one overflow)."""
    fid = np.asarray(face_id)
    if fid.dtype == bool or not (np.issubdtype(fid.dtype, np.integer) or fid.size == 0):
        raise ValidationError(f"face_id: expected integer face ids (-1 for empty), got dtype {fid.dtype}")
    fid = fid.reshape(-1)
    if fid.size and (fid.min() < -1 or fid.max() >= 2 ** 31):
        raise ValidationError(f"face_id: expected ids in [-1, 2^31), got {int(fid.min())} .. {int(fid.max())}")
    return fid.astype(np.int32)


class Renderer:
    """Renders scenes on one OpenCL device.

    device: None (CLSHADE_DEVICE, PYOPENCL_CTX, else PoCL's CPU device), a
    pyopencl.Device, or a substring of a platform or device name.  Program
    variants are built on first use and reused for the renderer's lifetime;
    so are the device buffers of the last frame size's interpolated G-buffer
    planes (24 bytes per pixel in float), which the next frame reuses.  A
    Renderer may be shared by threads.

    skip_hidden_faces: skip the back faces of closed meshes seen from outside
    (clshade.geometry.hidden_back_faces).  That assumes a closed mesh does not
    pass through itself; set it False for one that does (an everted part
    would otherwise lose its first-hit faces).
    rasterizer: the host rasterizer of every frame unless render() is told
    otherwise, one of clshade.settings.RASTERIZERS.
    target: how to drive the device (clshade.target.Target: zero-copy,
    fp64, points per work-item, kernel path, work-group size, defines);
    None: Target.for_device(device).
    zero_copy: None (the target's), True or False: kernels use the host
    arrays in place (CL_MEM_USE_HOST_PTR) instead of copies; shorthand for
    target.replace(zero_copy=...).
    vector_width: None (the target's, see vector_width()) or 1: points per
    work-item of the lighting kernels; 1 forces the scalar build (shorthand
    for target.replace(points_per_item=1))."""

    def __init__(self, device=None, *, target: Target | None = None, skip_hidden_faces: bool = True,
                 rasterizer: str = DEFAULT_RASTERIZER, zero_copy: bool | None = None,
                 vector_width: int | None = None):
        self.skip_hidden_faces = v.flag("skip_hidden_faces", skip_hidden_faces)
        self.rasterizer = check_rasterizer(rasterizer)
        if zero_copy not in (None, True, False):
            raise ValidationError(f"zero_copy: expected None (decide), True or False, got {zero_copy!r}")
        if vector_width is not None and (isinstance(vector_width, (bool, np.bool_)) or
                                         not isinstance(vector_width, (int, np.integer)) or vector_width != 1):
            raise ValidationError(f"vector_width: expected None (decide) or 1 (scalar kernels), got {vector_width!r}")
        if target is not None and not isinstance(target, Target):
            raise ValidationError(f"target: expected None or a clshade.Target, got {type(target).__name__}")
        self.device = find_device(device)
        target = Target.for_device(self.device) if target is None else target
        if zero_copy is not None:
            target = target.replace(zero_copy=bool(zero_copy))
        if vector_width is not None:
            target = target.replace(points_per_item=vector_width)
        problem = target.build_problem(self.device)
        if problem is not None:
            raise ValidationError(f"target: {problem}")
        self.target = target
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context,
                                     properties=cl.command_queue_properties.PROFILING_ENABLE)
        self.programs = ProgramCache(self.context, target)
        # kernels are shared by every frame: setting a kernel's arguments and
        # enqueueing it must not interleave with another thread's
        self._enqueue_lock = threading.Lock()
        self.memory = DeviceMemory(self.context, self.queue, target.zero_copy)
        # shadow maps kept between frames: remade only when geometry or a light moves
        self.shadow_maps = ShadowCache()
        self.sample_scratch = antialias.SampleScratch()     # supersampled frames' sample colours

    def __repr__(self) -> str:
        return f"Renderer({describe(self.device)}; {self.target.describe()})"

    # -- the device ----------------------------------------------------------
    def enqueue(self, kernel, n: int, args: dict, events: list | None = None) -> cl.Event:
        """Enqueue kernel over n items (rounded up to whole work-groups) with
        args by parameter name (clshade.abi.KERNELS); its event is appended
        to events."""
        ordered = abi.ordered(kernel.function_name, args)
        with self._enqueue_lock:
            kernel.set_args(*ordered)
            local = None if self.target.work_group is None else (self.target.work_group,)
            event = cl.enqueue_nd_range_kernel(self.queue, kernel, (_launch_size(n),), local)
        if events is not None:
            events.append(event)
        return event

    def check_frame_fits(self, width: int, height: int, precision: str) -> None:
        """Raise ValidationError when a width x height frame cannot be held by
        the device (largest buffer, total memory) or by the host."""
        import os
        n = width * height
        item = np.dtype(real_dtype(precision)).itemsize
        largest = 4 * n * item                      # the colour buffer
        device_total = n * (_REALS_PER_PIXEL * item + _BYTES_PER_PIXEL_FIXED) // 2
        host_total = n * (_REALS_PER_PIXEL * item + _BYTES_PER_PIXEL_FIXED + _RASTER_BYTES_PER_PIXEL)
        try:
            host_memory = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            host_memory = None
        gib = 2.0 ** 30
        problems = []
        if largest > self.device.max_mem_alloc_size:
            problems.append(f"a {largest / gib:.1f} GiB buffer, over the device's largest allocation "
                            f"({self.device.max_mem_alloc_size / gib:.1f} GiB)")
        if device_total > self.device.global_mem_size:
            problems.append(f"{device_total / gib:.1f} GiB on the device, over its "
                            f"{self.device.global_mem_size / gib:.1f} GiB")
        if host_memory and host_total > 0.8 * host_memory:
            problems.append(f"about {host_total / gib:.1f} GiB of host memory, over 80% of {host_memory / gib:.1f} GiB")
        if problems:
            raise ValidationError(f"width, height: a {width}x{height} {precision} frame needs "
                                  + " and ".join(problems) + "; render a smaller image")

    def vector_width(self, n: int, precision: str, row: int | None = None) -> int:
        """Points per work-item (lighting.h's VW): the target's points_per_item
        (8 or 16, explicit SIMD, on CPU devices whose OpenCL vectorisers give
        up on the lighting loop or do worse with it; 1 on GPUs, which spread
        work-items over their lanes themselves).  Where that width does not
        fit, 8 if it does (a target of 16), else 1: for fewer points than a
        work-item's, for tiled shading when rows (of length row) would split
        a work-item's pixels between tiles; and 1 for double precision
        (PoCL 3.0's double8 pow() returns Inf and NaN)."""
        vw = self.target.points_per_item
        if vw == 1 or precision == "double":
            return 1
        # the target's width, then 8 (the other wide build every CPU target was
        # measured with), never a width between the target's and 8 nor 4
        for width in (vw, 8) if vw > 8 else (vw,):
            if n >= width and (row is None or row % width == 0):
                return width
        return 1

    # -- public API --------------------------------------------------------
    def shade_points(self, positions, normals, material, lights, *, specular="blinn",
                     toon=None, precision="float", specialize=True, viewer="local") -> np.ndarray:
        """The lighting kernel at arbitrary eye-space points.

        positions, normals: (N, 3) float (any length normals; zero = no
        normal, ambient only); material: a Material; lights: PointLight /
        SpotLight or a sequence of them, taken to be in eye space already;
        specular: 'blinn' or 'phong'; toon: None, True (the lecture's bands)
        or a sequence of band lower edges; precision: float, double or fast;
        specialize: build for these lights' features (False: the uber kernel);
        viewer: 'local' (E = normalize(-p), as under a perspective camera) or
        'infinite' (E = (0, 0, 1), as under an orthographic camera).
        Returns (N, 4) RGBA, float32 (float64 for precision='double')."""
        specialize = v.flag("specialize", specialize)
        p = v.bounded_coordinates("positions", v.finite_array("positions", positions, (None, 3)))
        # unit length in float64 first: a normal of length 1e39 or 1e-300 would
        # not survive the cast to float32 (Inf or 0), and must light as its direction
        n = unit_rows(v.finite_array("normals", normals, (p.shape[0], 3)))
        material = packing.check_material(material)
        lights = packing.check_lights(lights)
        v.choice("specular", specular, SPECULAR_MODELS)
        v.choice("precision", precision, PRECISIONS)
        v.choice("viewer", viewer, VIEWERS)
        bands = packing.toon_bands(toon)
        real = real_dtype(precision)
        if precision == "fast":
            packing.check_fast_attenuation(lights, np.eye(4), *packing.bounding_sphere(p))
        plan = make_plan(lights, (material,), shading="toon" if bands is not None else "phong",
                         specular=specular, precision=precision, specialize=specialize, tiled=False,
                         viewer=viewer)
        count = p.shape[0]
        vw = self.vector_width(count, precision)
        kernel = self.programs.kernels("shade_vertices.cl", build_options(
            precision, specular, bands is not None, plan.defines + (f"VW={vw}",)))["shade_vertices"]
        result, out = self.memory.result((count, 4), real)
        up = self.memory.upload
        # held until the result is fetched: the buffers, and on a zero-copy
        # device the host arrays they wrap, must outlive the kernel
        args = {"n_points": count, "position": up(p.T.astype(real)), "normal": up(n.T.astype(real)),
                "material": up(np.zeros(count, np.int32)),
                **lighting_args(self.memory, plan, (material,), np.eye(4), bands, real), "color": out}
        self.enqueue(kernel, -(-count // vw), args)
        result = self.memory.fetch(result, out)
        del args
        return result

    def interpolate_colors(self, face_id, barycentric, faces, vertex_colors, background=(0, 0, 0, 1),
                           precision="float") -> np.ndarray:
        """Gouraud's interpolation step on its own (the gouraud_resolve kernel).

        face_id: (P,) int, -1 for empty; barycentric: (P, 3) weights of the
        face's corners; faces: (F, 3) int vertex ids; vertex_colors: (V, 4).
        Returns (P, 4): sum_i barycentric[:, i] * vertex_colors[faces[face_id, i]],
        background where face_id < 0."""
        real = real_dtype(v.choice("precision", precision, PRECISIONS))
        fid = _face_ids(face_id)
        bary = v.finite_array("barycentric", barycentric, (fid.size, 3))
        colors = v.finite_array("vertex_colors", vertex_colors, (None, 4))
        if colors.size and np.max(np.abs(colors)) > v.MAX_COLOUR:
            raise ValidationError(f"vertex_colors: components must lie within +-{v.MAX_COLOUR:g} "
                                  f"(float32 must hold their blends), got {np.max(np.abs(colors)):g}")
        f = v.as_array("faces", faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValidationError(f"faces: expected (F, 3) integer vertex ids, got {f.shape} {f.dtype}")
        if f.size and (f.min() < 0 or f.max() >= colors.shape[0]):
            raise ValidationError(f"faces: vertex ids must lie in [0, {colors.shape[0]})")
        if fid.size and fid.max() >= f.shape[0]:
            raise ValidationError(f"face_id: ids must be < {f.shape[0]} (the number of faces)")
        bg = v.rgba("background", background)
        kernel = self.programs.kernels("shade_vertices.cl", build_options(precision, "blinn", False))["gouraud_resolve"]
        result, out = self.memory.result((fid.size, 4), real)
        up = self.memory.upload
        args = {"n_pixels": fid.size, "face_id": up(fid), "bary": up(bary.T.astype(real)),
                "faces": up(f.astype(np.int32).reshape(-1)), "vertex_color": up(colors.astype(real)),
                **{f"bg_{c}": real(x) for c, x in zip("rgba", bg)}, "color": out}
        self.enqueue(kernel, fid.size, args)
        result = self.memory.fetch(result, out)
        del args                # (held until the fetch, as in shade_points)
        return result

    def settings(self, *, shading="phong", specular="blinn", precision="float", toon=True, specialize=True,
                 tiled=None, rasterizer=None, outline=None, shadow_map=None, shadow_filter=None) -> FrameSettings:
        """Every setting of a frame, validated (rasterizer None: the renderer's)."""
        return frame_settings(shading=shading, specular=specular, precision=precision, toon=toon,
                              specialize=specialize, tiled=tiled,
                              rasterizer=self.rasterizer if rasterizer is None else rasterizer, outline=outline,
                              shadow_map=shadow_map, shadow_filter=shadow_filter)

    def plan(self, scene: Scene, width: int = 1, height: int = 1, *, shading: str = "phong",
             specular: str = "blinn", precision: str = "float", specialize: bool = True, tiled=None,
             rasterizer=None, outline=None, shadow_map=None, shadow_filter=None, samples: int = 1) -> Plan:
        """What a render of scene would simulate, and why (see clshade.plan)."""
        width, height = _scene_and_size(scene, width, height)
        antialias.sample_size(width, height, samples)
        s = self.settings(shading=shading, specular=specular, precision=precision, specialize=specialize,
                          tiled=tiled, rasterizer=rasterizer, outline=outline, shadow_map=shadow_map,
                          shadow_filter=shadow_filter)
        return _with_antialiasing(self._plan(scene, width, height, s), samples, width, height, s.precision)

    def _plan(self, scene: Scene, width: int, height: int, s: FrameSettings, spheres=None) -> Plan:
        plan = make_plan(scene.lights, tuple(o.material for o in scene.objects), shading=s.shading,
                         specular=s.specular, precision=s.precision, specialize=s.specialize, tiled=s.tiled,
                         scene=scene, aspect=width / height, rasterizer=s.rasterizer,
                         shadow_map=s.shadow_map, shadow_filter=s.shadow_filter, spheres=spheres)
        # the outline is its own kernel: a line of the plan, not a define of the lighting variant
        return replace(plan, features=plan.features + (_outline.feature(s.outline),))

    def render(self, scene: Scene, width: int, height: int, shading: str = "phong",
               specular: str = "blinn", precision: str = "float", toon=True, *,
               specialize: bool = True, tiled=None, gbuffer: GBuffer | None = None,
               rasterizer: str | None = None, outline=None, shadow_map: int | None = None,
               shadow_filter: str | None = None, samples: int = 1) -> Frame:
        """Render scene into a width x height Frame.

        shading: flat (lighting once per face, Newell normal at the centroid),
        gouraud (lighting per vertex, colours interpolated), phong (lighting per
        pixel) or toon (per pixel with L.N quantised to the bands given by toon:
        True for the lecture's table, or a sequence of band edges).
        specialize: build a kernel for this scene's features and drop lights
        that light nothing visible (False: the uber kernel, every light).
        tiled: None (the plan decides), True or False: cull range-limited
        lights per 16x16 tile for per-pixel shading.
        gbuffer: relight an earlier frame's G-buffer (frame.gbuffer) instead
        of rasterizing again; valid when the scene's geometry, camera and
        image size are unchanged (lights and materials may change).
        rasterizer: the host rasterizer for this frame (None: the renderer's).
        outline: None, True (silhouettes and creases) or a table of
        clshade.outline's keys: toon outlines drawn after shading by one
        kernel over the G-buffer (built and enqueued only when asked).
        shadow_map, shadow_filter: texels per side (a power of two) and
        filter ("none", "pcf3", "pcf5") of the shadow maps of lights with
        shadows=True that do not set their own (None: 2048, "pcf3"); the
        maps are made (on a thread of their own, while the G-buffer is
        rasterized) or reused (clshade.shadows).
        samples: samples per pixel, 1, 4, 9 or 16 (clshade.antialias): the
        G-buffer is made and shaded on an ordered sqrt(N) x sqrt(N) grid per
        pixel, then box-filtered on the device; Frame.gbuffer is then the
        sample-resolution G-buffer (and a given gbuffer must be one)."""
        clock = _Stopwatch()
        with clock.stage("plan"):
            factor = antialias.grid_factor(samples)
            out_size = _scene_and_size(scene, width, height)
            job = self._plan_stage(scene, *antialias.sample_size(*out_size, samples), gbuffer, self.settings(
                shading=shading, specular=specular, precision=precision, toon=toon, specialize=specialize,
                tiled=tiled, rasterizer=rasterizer, outline=outline, shadow_map=shadow_map,
                shadow_filter=shadow_filter))
            job = dataclasses.replace(job, plan=_with_antialiasing(job.plan, samples, *out_size,
                                                                   job.settings.precision))
        mode = MODES[job.settings.shading]
        maps = None
        if job.plan.shadows:        # they need the scene and the lights only: made while the G-buffer is
            maps = make_maps(self.shadow_maps, scene, job.plan.lights, job.plan.shadows,
                             job.width / job.height, job.settings.rasterizer, job.settings.real)
        with clock.stage("build"):            # first, so that a first frame's build time is reported on its own
            kernels = mode.build(self, job)
            outline_kernel = None if job.settings.outline is None else \
                _outline.build(self.programs, job.settings.precision)
            resolve = None if factor == 1 else self.programs.kernels(
                "resolve.cl", ("-DCLSHADE_DOUBLE",) if job.settings.precision == "double" else ())["resolve_samples"]
        with clock.stage("raster"):
            geometry, gb = self._raster_stage(job, mode)
        with clock.stage("tiles"):
            shadow = None if maps is None else maps.result()
            lighting = frame_lighting(self.memory, job, gb, shadow, geometry)
        color, events = self._shade_stage(job, mode, kernels, geometry, gb, lighting, clock, outline_kernel,
                                          resolve=(resolve, factor))
        timings = dict(clock.timings, total=time.perf_counter() - clock.start,
                       kernel=_event_seconds(events["kernel"]), resolve=_event_seconds(events["resolve"]))
        s = job.settings
        return Frame(color=color, gbuffer=gb, timings=timings, shading=s.shading, specular=s.specular,
                     precision=s.precision, device=describe(self.device), plan=job.plan, rasterizer=s.rasterizer,
                     samples=int(samples), background=tuple(float(c) for c in job.scene.background))

    # -- the stages of a frame ---------------------------------------------
    def _plan_stage(self, scene, width, height, gbuffer, settings: FrameSettings) -> FrameJob:
        """Check everything a frame is given, then plan it: no kernel is built
        and nothing rasterized before the input is known to be good."""
        width, height = _scene_and_size(scene, width, height)
        spheres = object_spheres(scene)        # for the plan's light culling and the range check alike
        plan = self._plan(scene, width, height, settings, spheres)
        self.check_frame_fits(width, height, settings.precision)
        check_float_range(scene, settings.precision, spheres)
        check_gbuffer(gbuffer, scene, width, height, settings.real)
        return FrameJob(scene, width, height, settings, plan, gbuffer)

    def _raster_stage(self, job: FrameJob, mode) -> tuple:
        """(eye-space geometry or None, G-buffer): the given G-buffer, or a new
        one with what the mode reads of it; the geometry where the raster or
        the mode reads it."""
        scene = job.scene
        geometry = None
        if job.gbuffer is None or mode.shades_geometry or job.settings.outline is not None:
            geometry = eye_space_geometry(scene, cull_hidden=self.skip_hidden_faces, arrays=self.memory.host,
                                          vertex_records=mode.reads_vertex_records(job))
        if job.gbuffer is not None:
            return geometry, job.gbuffer
        needs = mode.raster_needs(job)
        gb = rasterize(geometry, scene.camera.projection_matrix(job.width / job.height), job.width, job.height,
                       dtype=job.settings.real, attributes=needs.attributes, barycentrics=needs.barycentrics,
                       backend=job.settings.rasterizer, arrays=self.memory.host, material_ids=needs.materials,
                       depth=job.settings.outline is not None)      # only the outline kernel reads depth
        gb.made_from = GeometryKey(scene)      # what check_gbuffer compares a later scene with
        return geometry, gb

    def _shade_stage(self, job: FrameJob, mode, kernels, geometry, gb, lighting, clock,
                     outline_kernel=None, resolve=(None, 1)) -> tuple:
        """Upload, shade and download (each timed): the colour image and the
        profiling events of the kernels, by Frame.timings entry.  The outline
        kernel, if any, draws on the shaded samples (its time counts as
        kernel time).  resolve: (the resolve_samples kernel, k) for a k x k
        supersampled job, whose samples are shaded into a device buffer and
        box-filtered into the (job.height / k, job.width / k) image, last;
        (None, 1) otherwise."""
        resolve_kernel, k = resolve
        real = job.settings.real
        with clock.stage("upload"):
            # the outline kernel reads what it draws on: READ_WRITE when it draws on the result itself
            color, out = self.memory.result((job.height // k, job.width // k, 4), real,
                                            read_write=outline_kernel is not None and k == 1)
            target = out
            sample_bytes = job.n_pixels * 4 * np.dtype(real).itemsize
            if k > 1:       # written by the shading kernels, read by the resolve
                target = self.sample_scratch.take(self.memory, sample_bytes)
            shading = mode.upload(self.memory, job, kernels, geometry, gb, lighting, target)
            if outline_kernel is not None:
                shading.launches.append(Launch(outline_kernel, job.n_pixels,
                                               _outline.launch_args(self.memory, job, geometry, gb, target)))
            if k > 1:
                n_out = (job.width // k) * (job.height // k)
                shading.launches.append(Launch(resolve_kernel, n_out, {
                    "n_pixels": n_out, "width": job.width // k, "factor": k, "samples": target, "color": out},
                    timing="resolve"))
            self.queue.finish()
        events = {"kernel": [], "resolve": []}
        with clock.stage("shade"):
            for launch in shading.launches:
                self.enqueue(launch.kernel, launch.items, launch.args, events[launch.timing])
            self.queue.finish()
        if k > 1:
            self.sample_scratch.give(sample_bytes, target)
        with clock.stage("download"):
            self.memory.fetch(color, out)
        return color, events
