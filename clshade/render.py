"""The renderer: host rasterizer + OpenCL lighting, and the Frame it returns."""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np
import pyopencl as cl

from . import packing
from . import validate as v
from .device import describe, find_device
from .errors import ValidationError
from .culling import TILE_SIZE, tile_light_lists
from .geometry import eye_space_geometry
from .plan import Plan, make_plan
from .programs import PRECISIONS, SPECULAR_MODELS, VIEWERS, ProgramCache, build_options
from .raster import GBuffer, rasterize
from .scene import Scene

SHADINGS = ("flat", "gouraud", "phong", "toon")
_MF = cl.mem_flags
#: Bytes per pixel a frame holds at once, in units of the real type's size:
#: G-buffer planes (position, normal, barycentrics: 9), colour (4) on host and
#: device, plus face id, material id and depth (4-byte each) on both sides.
_REALS_PER_PIXEL = 9 * 2 + 4 * 2
_BYTES_PER_PIXEL_FIXED = 3 * 4 * 2
#: Rasterizer working set per pixel (fragments, keys, float64 attributes).
_RASTER_BYTES_PER_PIXEL = 200


def _launch_size(n: int) -> int:
    """Global work size for n items: a multiple of 64, so the device can pick
    full work-groups (kernels clamp or guard the excess)."""
    return ((max(n, 1) + 63) // 64) * 64


def real_dtype(precision: str):
    """numpy dtype of the kernel's real type for a precision name."""
    return np.float64 if precision == "double" else np.float32


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    color: (H, W, 4) RGBA, float32 (float64 for precision='double'), linear and
    unclamped (several lights can sum above 1; to_uint8 and save clamp).
    gbuffer: the GBuffer it was shaded from.  timings: seconds per stage
    (plan: feature analysis and light culling; build: kernel compilation, 0
    once cached; raster; tiles: per-tile light lists (tiled plans); upload;
    shade; download; total; kernel: device time of the lighting kernels from
    OpenCL profiling events, part of shade; interpolate: device time of the
    G-buffer's position and normal planes, part of shade, 0 when the host
    made them).  shading, specular, precision:
    how it was made; plan: what was simulated and why (Plan.explain())."""
    color: np.ndarray
    gbuffer: GBuffer
    timings: dict
    shading: str
    specular: str
    precision: str
    device: str = ""
    plan: Plan | None = None

    def to_uint8(self) -> np.ndarray:
        """(H, W, 4) uint8: colour clamped to [0, 1] and rounded."""
        return np.floor(np.clip(self.color, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def save(self, path) -> None:
        """Write the frame as an RGBA PNG."""
        from PIL import Image
        Image.fromarray(self.to_uint8(), mode="RGBA").save(str(path))


class Renderer:
    """Renders scenes on one OpenCL device.

    device: None (CLSHADE_DEVICE, PYOPENCL_CTX, else PoCL's CPU device), a
    pyopencl.Device, or a substring of a platform or device name.  Program
    variants are built on first use and reused for the renderer's lifetime;
    so are the device buffers of the last frame size's interpolated G-buffer
    planes (24 bytes per pixel in float), which the next frame reuses.

    skip_hidden_faces: skip the back faces of closed meshes seen from outside
    (clshade.geometry.hidden_back_faces).  That assumes a closed mesh does not
    pass through itself; set it False for one that does (an everted part
    would otherwise lose its first-hit faces)."""

    def __init__(self, device=None, *, skip_hidden_faces: bool = True):
        self.skip_hidden_faces = bool(skip_hidden_faces)
        self.device = find_device(device)
        self.context = cl.Context([self.device])
        self.queue = cl.CommandQueue(self.context,
                                     properties=cl.command_queue_properties.PROFILING_ENABLE)
        self.programs = ProgramCache(self.context)
        # A CPU device works on host memory: buffers then wrap the numpy arrays
        # (CL_MEM_USE_HOST_PTR) instead of copying them in and out.
        self._zero_copy = bool(self.device.type & cl.device_type.CPU)
        # Device buffers for a frame's intermediate planes, kept for the next
        # frame of the same size: on a CPU device a new buffer's first touch
        # costs page faults, about as much as the kernel that fills it.
        self._scratch: dict = {}
        self._scratch_lock = threading.Lock()

    def __repr__(self) -> str:
        return f"Renderer({describe(self.device)})"

    # -- buffers ---------------------------------------------------------
    def _in(self, array: np.ndarray) -> cl.Buffer:
        array = np.ascontiguousarray(array)
        if array.nbytes == 0:                  # OpenCL has no empty buffers
            array = np.zeros(1, dtype=array.dtype)
        if self._zero_copy:                    # the buffer keeps a reference to the array
            return cl.Buffer(self.context, _MF.READ_ONLY | _MF.USE_HOST_PTR, hostbuf=array)
        return cl.Buffer(self.context, _MF.READ_ONLY | _MF.COPY_HOST_PTR, hostbuf=array)

    def _out(self, nbytes: int) -> cl.Buffer:
        return cl.Buffer(self.context, _MF.WRITE_ONLY, size=max(int(nbytes), 1))

    def _take_scratch(self, nbytes: int, count: int) -> list:
        """count device buffers of nbytes each, reused from an earlier frame where there are."""
        with self._scratch_lock:
            free = self._scratch.get(nbytes, [])
            taken = [free.pop() for _ in range(min(count, len(free)))]
        # READ_WRITE: one kernel writes them, the next reads them
        return taken + [cl.Buffer(self.context, _MF.READ_WRITE, size=max(int(nbytes), 1))
                        for _ in range(count - len(taken))]

    def _give_scratch(self, nbytes: int, buffers: list) -> None:
        """Keep buffers (from _take_scratch, no kernel using them any more) for
        the next frame; only the latest size is kept (at most 2 buffers)."""
        with self._scratch_lock:
            free = self._scratch.get(nbytes, [])
            self._scratch = {nbytes: (free + list(buffers))[:2]}

    def _result(self, shape, dtype) -> tuple[np.ndarray, cl.Buffer]:
        """A host array and the buffer a kernel writes it through (on a CPU
        device the same memory; read it with _fetch)."""
        array = np.empty(shape, dtype=dtype)
        if self._zero_copy and array.nbytes:
            return array, cl.Buffer(self.context, _MF.WRITE_ONLY | _MF.USE_HOST_PTR, hostbuf=array)
        return array, self._out(array.nbytes)

    def _fetch(self, array: np.ndarray, buffer: cl.Buffer) -> np.ndarray:
        """array, holding what the queued kernels wrote to buffer (from _result)."""
        if array.nbytes == 0:
            return array
        if self._zero_copy:
            # mapping a USE_HOST_PTR buffer synchronises the host array itself
            mapped, _ = cl.enqueue_map_buffer(self.queue, buffer, cl.map_flags.READ, 0, array.shape, array.dtype)
            mapped.base.release(self.queue)
            self.queue.finish()
        else:
            cl.enqueue_copy(self.queue, array, buffer)
        return array

    def _lighting_args(self, plan: Plan, materials, view, bands, real, tile_records=None) -> list:
        """The LIGHTING_PARAMS of lighting.h for a plan (lights moved to eye space by view).

        tile_records: plan.tile_lights already packed, when the caller has them."""
        band_array = np.zeros(1) if bands is None else bands
        if tile_records is None:
            tile_records = packing.pack_lights(plan.tile_lights, view, plan.fold_attenuation)
        return [np.int32(len(plan.lights)),
                self._in(packing.pack_lights(plan.lights, view, plan.fold_attenuation).astype(real)),
                self._in(packing.pack_materials(materials).astype(real)),
                self._in(packing.ambient_sum(plan.all_lights).astype(real)),
                np.int32(0 if bands is None else bands.size),
                self._in(band_array.astype(real)),
                np.int32(len(plan.tile_lights)),
                self._in(tile_records.astype(real))]

    def _run(self, kernel, n: int, args: list, events: list | None = None) -> cl.Event:
        kernel.set_args(*args)
        event = cl.enqueue_nd_range_kernel(self.queue, kernel, (_launch_size(n),), None)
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

    def _vector_width(self, n: int, precision: str, row: int | None = None) -> int:
        """Points per work-item (lighting.h's VW): 8, explicit SIMD, on CPU
        devices, whose OpenCL vectorisers give up on the lighting loop; 1 on
        GPUs, which spread work-items over their lanes themselves.  1 also for
        fewer than 8 points, for tiled shading when rows (of length row)
        would split a work-item's pixels between tiles, and for double
        precision (PoCL 3.0's double8 pow() returns Inf and NaN)."""
        if (not self.device.type & cl.device_type.CPU or n < 8 or (row is not None and row % 8)
                or precision == "double"):
            return 1
        return 8

    def _variant(self, source: str, precision: str, specular: str, toon: bool, defines: tuple = ()) -> dict:
        return self.programs.kernels(source, build_options(precision, specular, toon, defines))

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
        p = v.bounded_coordinates("positions", v.finite_array("positions", positions, (None, 3)))
        n = v.finite_array("normals", normals, (p.shape[0], 3))
        material = packing.check_material(material)
        lights = packing.check_lights(lights)
        v.choice("specular", specular, SPECULAR_MODELS)
        v.choice("precision", precision, PRECISIONS)
        v.choice("viewer", viewer, VIEWERS)
        bands = packing.toon_bands(toon)
        real = real_dtype(precision)
        plan = make_plan(lights, (material,), shading="toon" if bands is not None else "phong",
                         specular=specular, precision=precision, specialize=specialize, tiled=False,
                         viewer=viewer)
        count = p.shape[0]
        vw = self._vector_width(count, precision)
        kern = self._variant("shade_vertices.cl", precision, specular, bands is not None,
                             plan.defines + (f"VW={vw}",))["shade_vertices"]
        result, out = self._result((count, 4), real)
        args = [np.int32(count), self._in(p.T.astype(real)), self._in(n.T.astype(real)),
                self._in(np.zeros(count, np.int32))]
        args += self._lighting_args(plan, (material,), np.eye(4), bands, real)
        self._run(kern, -(-count // vw), args + [out])
        return self._fetch(result, out)

    def interpolate_colors(self, face_id, barycentric, faces, vertex_colors, background=(0, 0, 0, 1),
                           precision="float") -> np.ndarray:
        """Gouraud's interpolation step on its own (the gouraud_resolve kernel).

        face_id: (P,) int, -1 for empty; barycentric: (P, 3) weights of the
        face's corners; faces: (F, 3) int vertex ids; vertex_colors: (V, 4).
        Returns (P, 4): sum_i barycentric[:, i] * vertex_colors[faces[face_id, i]],
        background where face_id < 0."""
        real = real_dtype(v.choice("precision", precision, PRECISIONS))
        fid = np.asarray(face_id, dtype=np.int32).reshape(-1)
        bary = v.finite_array("barycentric", barycentric, (fid.size, 3))
        colors = v.finite_array("vertex_colors", vertex_colors, (None, 4))
        f = np.asarray(faces)
        if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
            raise ValidationError(f"faces: expected (F, 3) integer vertex ids, got {f.shape} {f.dtype}")
        if f.size and (f.min() < 0 or f.max() >= colors.shape[0]):
            raise ValidationError(f"faces: vertex ids must lie in [0, {colors.shape[0]})")
        if fid.size and fid.max() >= f.shape[0]:
            raise ValidationError(f"face_id: ids must be < {f.shape[0]} (the number of faces)")
        bg = [real(c) for c in v.rgba("background", background)]
        kern = self._variant("shade_vertices.cl", precision, "blinn", False)["gouraud_resolve"]
        result, out = self._result((fid.size, 4), real)
        self._run(kern, fid.size, [np.int32(fid.size), self._in(fid), self._in(bary.T.astype(real)),
                                   self._in(f.astype(np.int32).reshape(-1)), self._in(colors.astype(real)),
                                   *bg, out])
        return self._fetch(result, out)

    def plan(self, scene: Scene, width: int = 1, height: int = 1, *, shading: str = "phong",
             specular: str = "blinn", precision: str = "float", specialize: bool = True, tiled=None) -> Plan:
        """What a render of scene would simulate, and why (see clshade.plan)."""
        if not isinstance(scene, Scene):
            raise ValidationError(f"scene: expected a clshade.Scene, got {type(scene).__name__}")
        width, height = v.image_size(width, height)
        v.choice("shading", shading, SHADINGS)
        v.choice("specular", specular, SPECULAR_MODELS)
        v.choice("precision", precision, PRECISIONS)
        if tiled not in (None, True, False):
            raise ValidationError(f"tiled: expected None (decide), True or False, got {tiled!r}")
        return make_plan(scene.lights, tuple(o.material for o in scene.objects), shading=shading,
                         specular=specular, precision=precision, specialize=bool(specialize), tiled=tiled,
                         scene=scene, aspect=width / height)

    def render(self, scene: Scene, width: int, height: int, shading: str = "phong",
               specular: str = "blinn", precision: str = "float", toon=True, *,
               specialize: bool = True, tiled=None, gbuffer: GBuffer | None = None) -> Frame:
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
        image size are unchanged (lights and materials may change)."""
        t0 = time.perf_counter()
        plan = self.plan(scene, width, height, shading=shading, specular=specular, precision=precision,
                         specialize=specialize, tiled=tiled)
        bands = packing.toon_bands(toon if shading == "toon" else None)
        if shading == "toon" and bands is None:
            raise ValidationError("toon: shading='toon' needs bands (True or a sequence), got None")
        self.check_frame_fits(width, height, precision)
        real = real_dtype(precision)
        t_plan = time.perf_counter()
        # Kernels first, so that a first frame's build time is reported on its own.
        per_pixel = shading in ("phong", "toon")
        # Per-pixel shading of a new G-buffer interpolates its position and
        # normal planes on the device; tiled shading culls lights with them
        # on the host first, and a given G-buffer brings its own.
        n_faces = sum(o.mesh.n_faces for o in scene.objects)
        n_vertices = sum(o.mesh.n_vertices for o in scene.objects)
        device_attributes = (per_pixel and gbuffer is None and not plan.tiled
                             and 0 < n_faces and 3 * max(n_faces, n_vertices) < 2 ** 31)   # int offsets
        if per_pixel:
            vw = self._vector_width(width * height, precision, width if plan.tiled else None)
            kern = self._variant("shade_pixels.cl", precision, specular, bands is not None,
                                 plan.defines + (f"VW={vw}",))["shade_pixels"]
            if device_attributes:
                interpolate = self.programs.kernels(
                    "interpolate.cl", ("-DCLSHADE_DOUBLE",) if precision == "double" else ())["interpolate_gbuffer"]
        else:
            n_points = sum(o.mesh.n_vertices if shading == "gouraud" else o.mesh.n_faces for o in scene.objects)
            vw = self._vector_width(n_points, precision)
            kerns = self._variant("shade_vertices.cl", precision, specular, False, plan.defines + (f"VW={vw}",))
        t_build = time.perf_counter()

        if gbuffer is not None:
            if not isinstance(gbuffer, GBuffer):
                raise ValidationError(f"gbuffer: expected a clshade.GBuffer, got {type(gbuffer).__name__}")
            if gbuffer.face_id.shape != (height, width) or gbuffer.dtype != real:
                raise ValidationError(f"gbuffer: expected a {width}x{height} {np.dtype(real).name} G-buffer, got "
                                      f"{gbuffer.width}x{gbuffer.height} {gbuffer.dtype}")
            if gbuffer.material_id.max(initial=-1) >= len(scene.objects):
                raise ValidationError("gbuffer: its material ids do not fit this scene's objects")
        geom = eye_space_geometry(scene, cull_hidden=self.skip_hidden_faces) \
            if gbuffer is None or not per_pixel else None
        gb = gbuffer if gbuffer is not None else \
            rasterize(geom, scene.camera.projection_matrix(width / height), width, height, dtype=real,
                      attributes=per_pixel and not device_attributes,  # Gouraud and flat read none
                      barycentrics=shading != "flat")                  # flat reads face ids only
        t_raster = time.perf_counter()

        n_pix = width * height
        bg = [real(c) for c in scene.background]
        view = scene.camera.view
        tile_records = packing.pack_lights(plan.tile_lights, view, plan.fold_attenuation)
        light_args = self._lighting_args(plan, tuple(o.material for o in scene.objects), view, bands, real,
                                         tile_records)
        tiles_x, offsets, ids = 1, np.zeros(2, np.int32), np.zeros(1, np.int32)
        if plan.tiled:
            no_ambient = [not any(light.ambient[:3]) for light in plan.tile_lights]
            tiles_x, offsets, ids = tile_light_lists(gb.position_planes, gb.covered, tile_records, TILE_SIZE,
                                                     cone_only=no_ambient)
        t_tiles = time.perf_counter()
        color, out = self._result((height, width, 4), real)
        events: list = []
        flat_face = gb.face_id.reshape(-1)
        attribute_events: list = []
        plane_bytes = 3 * n_pix * np.dtype(real).itemsize       # one (3, H, W) plane set
        if per_pixel:
            if device_attributes:
                # the same planes GBuffer.position_planes / normal_planes would give, made on the device
                planes = self._take_scratch(plane_bytes, 2)
                attribute_args = [np.int32(n_pix), self._in(flat_face), self._in(gb.bary_planes),
                                  self._in(geom.faces.reshape(-1)), self._in(geom.vertices.astype(real)),
                                  self._in(geom.vertex_normals.astype(real)), *planes]
            else:
                planes = [self._in(gb.position_planes), self._in(gb.normal_planes)]
            bufs = [*planes, self._in(gb.material_id.reshape(-1))]
            tile_args = [np.int32(width), np.int32(tiles_x), self._in(offsets), self._in(ids)]
            self.queue.finish()
            t_upload = time.perf_counter()
            if device_attributes:
                self._run(interpolate, n_pix, attribute_args, attribute_events)
            self._run(kern, -(-n_pix // vw), [np.int32(n_pix), *bufs, *bg, *light_args, *tile_args, out], events)
        else:
            if shading == "gouraud":
                pts, nrm, mats = geom.vertices, geom.vertex_normals, geom.vertex_material
            else:
                pts, nrm, mats = geom.face_centroids, geom.face_normals, geom.face_material
            count = pts.shape[0]
            point_colors = self._out(count * 4 * np.dtype(real).itemsize)
            point_bufs = [self._in(pts.T.astype(real)), self._in(nrm.T.astype(real)), self._in(mats)]
            face_buf = self._in(flat_face)
            if shading == "gouraud":
                resolve_bufs = [self._in(gb.bary_planes), self._in(geom.faces.reshape(-1))]
            self.queue.finish()
            t_upload = time.perf_counter()
            self._run(kerns["shade_vertices"], -(-count // vw),
                      [np.int32(count), *point_bufs, *light_args, point_colors], events)
            if shading == "gouraud":
                self._run(kerns["gouraud_resolve"], n_pix,
                          [np.int32(n_pix), face_buf, *resolve_bufs, point_colors, *bg, out], events)
            else:
                self._run(kerns["flat_resolve"], n_pix,
                          [np.int32(n_pix), face_buf, point_colors, *bg, out], events)
        self.queue.finish()
        t_shade = time.perf_counter()
        if device_attributes:
            self._give_scratch(plane_bytes, planes)
        self._fetch(color, out)
        t_end = time.perf_counter()
        timings = {"plan": t_plan - t0, "build": t_build - t_plan, "raster": t_raster - t_build,
                   "tiles": t_tiles - t_raster, "upload": t_upload - t_tiles, "shade": t_shade - t_upload,
                   "download": t_end - t_shade, "total": t_end - t0,
                   # device time of the lighting kernels, from OpenCL profiling events
                   "kernel": sum((e.profile.end - e.profile.start) * 1e-9 for e in events),
                   # and of the G-buffer interpolation on the device (0 when the host made the planes)
                   "interpolate": sum((e.profile.end - e.profile.start) * 1e-9 for e in attribute_events)}
        return Frame(color=color, gbuffer=gb, timings=timings, shading=shading, specular=specular,
                     precision=precision, device=describe(self.device), plan=plan)
