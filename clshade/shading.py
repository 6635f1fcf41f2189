"""The shading modes as objects: per pixel, per vertex, per face.

Every mode runs the one lighting function (kernels/lighting.h) on its own
point set and says, for the stages of a frame (clshade.render):

- what it needs from the G-buffer (:meth:`raster_needs`: barycentrics, and
  whether the host interpolates the position and normal planes) and whether
  it reads the eye-space geometry itself (``shades_geometry``);
- which kernels it builds (:meth:`build`);
- what it uploads and which kernels it enqueues (:meth:`upload`, returning a
  :class:`ShadingPass`: its kernel launches, each with its arguments by name).

=============  =========================================================
mode           where the lighting runs
=============  =========================================================
PerPixel       phong, toon: every covered pixel (shade_pixels.cl)
PerVertex      gouraud: every vertex, colours blended per pixel
PerFace        flat: every face's centroid, its colour per pixel
=============  =========================================================
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import packing, rows_compiled
from .culling import TILE_SIZE, tile_boxes_interpolated, tile_light_lists
from .programs import build_options


@dataclass(frozen=True)
class FrameJob:
    """What every stage of one frame reads: the scene, the image size, the
    validated settings (clshade.settings.FrameSettings), the plan, and the
    G-buffer to relight (None: rasterize)."""
    scene: object
    width: int
    height: int
    settings: object
    plan: object
    gbuffer: object = None

    @property
    def n_pixels(self) -> int:
        return self.width * self.height


@dataclass(frozen=True)
class RasterNeeds:
    """What a mode reads of a new G-buffer: attributes, the position and
    normal planes made by the host now; barycentrics, the barycentric planes;
    materials, the material_id plane (False: left to its first use).  No
    mode reads the depth plane: the renderer has it made only for the
    outline kernel."""
    attributes: bool
    barycentrics: bool
    materials: bool = True


@dataclass
class Lighting:
    """A frame's lighting arguments (clshade.abi.LIGHTING by name, uploaded)
    and its per-tile light lists (tiled plans; otherwise one empty tile):
    tile t's lights are tile_ids[tile_offsets[t]:tile_offsets[t + 1]]
    (tile_offsets (T + 1,) int32, tile_ids (M,) int32, T = tiles_x * tiles
    down)."""
    args: dict
    tiles_x: int = 1
    tile_offsets: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int32))
    tile_ids: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int32))


@dataclass
class Launch:
    """One kernel to enqueue over `items` work-items with its arguments by
    name; timing: the Frame.timings entry its device time adds to."""
    kernel: object
    items: int
    args: dict
    timing: str = "kernel"


@dataclass(frozen=True)
class ModeKernels:
    """The kernels a mode built for one frame: shade, its lighting kernel,
    built for vector_width points per work-item; resolve, the per-pixel pass
    after a per-point one (None where the mode has none)."""
    vector_width: int
    shade: object
    resolve: object = None


@dataclass
class ShadingPass:
    """The launches of one frame's shading, in order."""
    launches: list


def background(scene, real) -> dict:
    """The background colour as the kernels' bg_r .. bg_a scalars."""
    return {f"bg_{c}": real(value) for c, value in zip("rgba", scene.background)}


def lighting_args(memory, plan, materials, view, bands, real, tile_records=None, shadow=None) -> dict:
    """clshade.abi.LIGHTING by name, uploaded: plan's lights moved to eye space
    by view (4, 4), materials, the ambient sum, the toon bands (None: no
    toon) and the tiled lights (tile_records: plan.tile_lights already
    packed, when the caller has them) and the shadow records and maps
    (shadow: clshade.shadows.ShadowCache.frame's pair; None: no light casts
    shadows, and the kernel, built without SHADOWS, reads neither)."""
    if shadow is None:
        shadow = (np.zeros(1, real), np.zeros(1, real))
    if tile_records is None:
        tile_records = packing.pack_lights(plan.tile_lights, view, plan.fold_attenuation)
    return {"n_lights": len(plan.lights),
            "lights": memory.upload(packing.pack_lights(plan.lights, view, plan.fold_attenuation).astype(real)),
            "materials": memory.upload(packing.pack_materials(materials).astype(real)),
            "ambient": memory.upload(packing.ambient_sum(plan.all_lights).astype(real)),
            "n_toon_bands": 0 if bands is None else bands.size,
            "toon_bands": memory.upload((np.zeros(1) if bands is None else bands).astype(real)),
            "n_extra": len(plan.tile_lights),
            "extra_lights": memory.upload(tile_records.astype(real)),
            "shadows": memory.upload(shadow[0]), "shadow_maps": memory.upload(shadow[1])}


def frame_lighting(memory, job: FrameJob, gbuffer, shadow=None, geometry=None) -> Lighting:
    """The lighting of a frame, with the per-tile light lists of a tiled plan
    (culled on the host with the boxes of the G-buffer's positions: from its
    position planes where it has them, else interpolated from its
    barycentrics and geometry's vertices without making the planes, the
    same boxes); shadow: as for lighting_args."""
    plan, scene = job.plan, job.scene
    view = scene.camera.view
    tile_records = packing.pack_lights(plan.tile_lights, view, plan.fold_attenuation)
    lighting = Lighting(lighting_args(memory, plan, tuple(o.material for o in scene.objects), view,
                                      job.settings.bands, job.settings.real, tile_records, shadow))
    if plan.tiled:
        # a spotlight without ambient lights nothing outside its cone, so its cone may cull it too
        cone_only = [not any(light.ambient[:3]) for light in plan.tile_lights]
        boxes = None
        if geometry is not None and "position" in gbuffer.pending:
            # the kernel interpolates the planes itself: the host need not make them for the boxes
            # (which read the barycentrics of covered pixels only)
            boxes = tile_boxes_interpolated(gbuffer.face_id, gbuffer.bary_planes_where_covered, geometry.faces,
                                            geometry.vertices, TILE_SIZE)
        planes, covered = (gbuffer.position_planes, gbuffer.covered) if boxes is None else (None, None)
        lighting.tiles_x, lighting.tile_offsets, lighting.tile_ids = tile_light_lists(
            planes, covered, tile_records, TILE_SIZE, cone_only=cone_only, boxes=boxes)
    return lighting


def lighting_kernels(programs, source: str, settings, plan, vector_width: int, toon: bool, defines=()) -> dict:
    """{name: kernel} of the lighting variant of source for these settings and
    plan (and the mode's own defines)."""
    options = build_options(settings.precision, settings.specular, toon,
                            plan.defines + tuple(defines) + (f"VW={vector_width}",))
    return programs.kernels(source, options)


class PerPixel:
    """Lighting at every covered pixel, on the G-buffer's interpolated
    position and normal (phong; toon with L.N in bands)."""
    shades_geometry = False        # it reads the G-buffer's planes, not the mesh

    def __init__(self, name: str):
        self.name = name

    def attributes_on_device(self, job: FrameJob) -> bool:
        """Whether the device interpolates the position and normal planes (the
        shade_barycentrics kernel) instead of the host: for a new G-buffer
        (a given one brings its own planes), while the kernel's int offsets
        (3 * faces, 3 * vertices) fit.  Tiled frames too: their culling boxes
        come from the barycentrics (culling.tile_boxes_interpolated), or,
        without numba, from planes the host makes for them alone."""
        objects = job.scene.objects
        n_faces = sum(o.mesh.n_faces for o in objects)
        n_vertices = sum(o.mesh.n_vertices for o in objects)
        return job.gbuffer is None and 0 < n_faces and 3 * max(n_faces, n_vertices) < 2 ** 31

    def one_material(self, job: FrameJob) -> bool:
        """Whether the kernel reads face ids for the material plane: one object
        (so one material, 0, wherever a face covers the pixel), interpolating
        on the device.  The host then leaves the material_id plane to its
        first use (it writes 8 MB less at 1920x1080 and the kernel reads the
        face ids it reads anyway)."""
        return self.attributes_on_device(job) and len(job.scene.objects) == 1

    def raster_needs(self, job: FrameJob) -> RasterNeeds:
        return RasterNeeds(attributes=not self.attributes_on_device(job), barycentrics=True,
                           materials=not self.one_material(job))

    def reads_vertex_records(self, job: FrameJob) -> bool:
        """Whether the kernel reads float32 vertex records
        (SceneGeometry.vertex_records): a float frame interpolating on the device."""
        return self.attributes_on_device(job) and np.dtype(job.settings.real) == np.float32

    def build(self, renderer, job: FrameJob) -> ModeKernels:
        s, plan = job.settings, job.plan
        vw = renderer.vector_width(job.n_pixels, s.precision, job.width if plan.tiled else None)
        name = "shade_barycentrics" if self.attributes_on_device(job) else "shade_pixels"
        defines = ("CLSHADE_ONE_MATERIAL",) if self.one_material(job) else ()
        return ModeKernels(vw, lighting_kernels(renderer.programs, "shade_pixels.cl", s, plan, vw, s.toon,
                                                defines)[name])

    def upload(self, memory, job: FrameJob, kernels: ModeKernels, geometry, gbuffer, lighting: Lighting,
               color) -> ShadingPass:
        real, n = job.settings.real, job.n_pixels
        material = None
        if self.attributes_on_device(job):
            # the position and normal planes GBuffer.position_planes / normal_planes would give,
            # interpolated in the lighting kernel itself (never written out)
            face_id = memory.upload(gbuffer.face_id.reshape(-1))
            if self.one_material(job):
                material = face_id          # CLSHADE_ONE_MATERIAL: -1 where empty, material 0 elsewhere
            # (shade_barycentrics discards what it reads of empty pixels' barycentrics)
            points = {"face_id": face_id, "bary": memory.upload(gbuffer.bary_planes_where_covered),
                      "faces": memory.upload(geometry.faces.reshape(-1)),
                      "vertex_records": _vertex_records(geometry, real, memory)}
        else:
            points = {"position": memory.upload(gbuffer.position_planes),
                      "normal": memory.upload(gbuffer.normal_planes)}
        return ShadingPass([Launch(kernels.shade, -(-n // kernels.vector_width), {
            "n_pixels": n, **points,
            "material": memory.upload(gbuffer.material_id.reshape(-1)) if material is None else material,
            **background(job.scene, real), **lighting.args,
            "image_width": job.width, "tiles_x": lighting.tiles_x,
            "tile_offsets": memory.upload(lighting.tile_offsets), "tile_lights": memory.upload(lighting.tile_ids),
            "color": color})])


def _vertex_records(geometry, real, memory):
    """The vertices' eye-space positions and normals as the kernels' vertex
    records ((V, 8) in their real type: position, normal, two zeros; see
    rows_compiled.RECORD_WIDTH), uploaded: the records eye_space_geometry made
    alongside when it has them, else made now in an array of the host pool
    (a fresh array per frame costs its page faults again)."""
    records = geometry.vertex_records if np.dtype(real) == np.float32 else None
    if records is None:
        n = geometry.vertices.shape[0]
        records = memory.host.empty((n, rows_compiled.RECORD_WIDTH), real)
        records[:, rows_compiled.POSITION_COLUMN:rows_compiled.POSITION_COLUMN + 3] = geometry.vertices
        records[:, rows_compiled.NORMAL_COLUMN:rows_compiled.NORMAL_COLUMN + 3] = geometry.vertex_normals
        records[:, 6:] = 0.0
    return memory.upload(records)


class _PerPoint:
    """Lighting at mesh points (shade_vertices), then a per-pixel resolve of
    their colours (gouraud_resolve / flat_resolve)."""
    shades_geometry = True         # its points are the mesh's
    resolve = ""

    def __init__(self, name: str):
        self.name = name

    def reads_vertex_records(self, job: FrameJob) -> bool:
        """False: its points are rounded where they are gathered (points())."""
        return False

    def count(self, objects) -> int:
        raise NotImplementedError

    def points(self, geometry) -> tuple:
        """Eye-space (positions (N, 3), normals (N, 3), material ids (N,)) of the lit points."""
        raise NotImplementedError

    def point_planes(self, geometry, real, arrays) -> tuple:
        """(positions (3, N), normals (3, N)) of the lit points as planes of dtype real
        (what shade_vertices reads), from the ArrayPool arrays."""
        positions, normals, _ = self.points(geometry)
        return rows_compiled.planes(positions, real, arrays), rows_compiled.planes(normals, real, arrays)

    def resolve_args(self, memory, geometry, gbuffer, point_colors) -> dict:
        """The resolve kernel's own arguments: the lit points' colours and what it
        reads of the G-buffer besides face ids."""
        raise NotImplementedError

    def build(self, renderer, job: FrameJob) -> ModeKernels:
        s = job.settings
        vw = renderer.vector_width(self.count(job.scene.objects), s.precision)
        kernels = lighting_kernels(renderer.programs, "shade_vertices.cl", s, job.plan, vw, False)
        return ModeKernels(vw, kernels["shade_vertices"], resolve=kernels[self.resolve])

    def upload(self, memory, job: FrameJob, kernels: ModeKernels, geometry, gbuffer, lighting: Lighting,
               color) -> ShadingPass:
        real, n = job.settings.real, job.n_pixels
        position_planes, normal_planes = self.point_planes(geometry, real, memory.host)
        materials = self.points(geometry)[2]
        count = position_planes.shape[1]
        # written by the lighting kernel, read by the resolve
        point_colors = memory.intermediate(count * 4 * np.dtype(real).itemsize)
        light = Launch(kernels.shade, -(-count // kernels.vector_width), {
            "n_points": count, "position": memory.upload(position_planes),
            "normal": memory.upload(normal_planes),
            "material": memory.upload(materials),
            **lighting.args, "color": point_colors})
        resolve = Launch(kernels.resolve, n, {
            "n_pixels": n, "face_id": memory.upload(gbuffer.face_id.reshape(-1)),
            **self.resolve_args(memory, geometry, gbuffer, point_colors), **background(job.scene, real),
            "color": color})
        return ShadingPass([light, resolve])


class PerVertex(_PerPoint):
    """Gouraud: lighting at every vertex, colours blended per pixel by the
    G-buffer's perspective-correct barycentrics."""
    resolve = "gouraud_resolve"

    def raster_needs(self, job: FrameJob) -> RasterNeeds:
        # the resolve reads face ids: the material plane is left to its first use
        return RasterNeeds(attributes=False, barycentrics=True, materials=False)

    def count(self, objects) -> int:
        return sum(o.mesh.n_vertices for o in objects)

    def points(self, geometry) -> tuple:
        return geometry.vertices, geometry.vertex_normals, geometry.vertex_material

    def resolve_args(self, memory, geometry, gbuffer, point_colors) -> dict:
        # (gouraud_resolve reads covered pixels' barycentrics only)
        return {"bary": memory.upload(gbuffer.bary_planes_where_covered),
                "faces": memory.upload(geometry.faces.reshape(-1)), "vertex_color": point_colors}


class PerFace(_PerPoint):
    """Flat: lighting once per face (Newell normal at the centroid), that
    colour on every pixel of the face.  Reads face ids only (no barycentrics)."""
    resolve = "flat_resolve"

    def raster_needs(self, job: FrameJob) -> RasterNeeds:
        return RasterNeeds(attributes=False, barycentrics=False, materials=False)

    def count(self, objects) -> int:
        return sum(o.mesh.n_faces for o in objects)

    def points(self, geometry) -> tuple:
        return geometry.face_centroids, geometry.face_normals, geometry.face_material

    def point_planes(self, geometry, real, arrays) -> tuple:
        return geometry.face_planes(real)      # the normals beside the centroids, from the geometry's pool

    def resolve_args(self, memory, geometry, gbuffer, point_colors) -> dict:
        return {"face_color": point_colors}


#: The mode object of each name in clshade.settings.SHADINGS.
MODES = {"flat": PerFace("flat"), "gouraud": PerVertex("gouraud"), "phong": PerPixel("phong"),
         "toon": PerPixel("toon")}
