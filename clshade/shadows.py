"""Shadow maps: which lights cast shadows, their maps made on the host, packed for the kernels.

A light with ``shadows=True`` gets, on the host and with the G-buffer's own
rasterizer (its depth-only scan, clshade.raster_depth; both sides of every
face, none of the camera's hidden faces skipped: the light sees faces the
camera does not; only what can cast no shadow is left out, left_out_faces):

- a spot (cone half-angle up to MAX_SPOT_MAP_HALF_ANGLE): one perspective map
  over its cone (a few texels wider, for the filter);
- a point light, or a spot with a wider cone: a cube map, six 90-degree
  perspective faces along the world axes (each a few texels wider than 90
  degrees, so filter samples near a seam stay on one face);
- a directional light: one orthographic map along the light, fitted to the
  objects inside the view frustum (the receivers), deep enough to hold every
  object between them and the light (the casters).

Each texel holds the depth along the map's axis (in world units) of the
nearest surface, float32; kernels/shadow.h compares a point's own depth with
it, less a slope-scaled bias.  Maps are kept (ShadowCache) and remade only
when the geometry (meshes, model matrices) or the light moves, or the size
or the fitted box changes: relighting a G-buffer with the same lights and
geometry reuses them.  A new map takes the memory of an evicted one.  Each
map is followed by its block bounds (map_bounds), which let the lookup skip
the filter's taps where they all agree.  Renderer.render makes a frame's
maps on a thread of their own (make_maps) while it rasterizes the G-buffer.
"""
from __future__ import annotations

import dataclasses
import os
import threading
import time
from collections import OrderedDict
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from . import abi, culling, transforms
from . import arrays as _arrays
from .errors import ValidationError
from .geometry import SceneGeometry, _dot3

#: shadow_filter names and their PCF radius in texels ((2r + 1)^2 samples).
FILTERS = {"none": 0, "pcf3": 1, "pcf5": 2}
DEFAULT_MAP_SIZE = 2048
DEFAULT_FILTER = "pcf3"
MIN_MAP_SIZE, MAX_MAP_SIZE = 16, 8192
#: Spots with a wider cone get a cube map: a perspective map's texels grow
#: as 1/cos^2 towards its edge, and no single map reaches 90 degrees.
MAX_SPOT_MAP_HALF_ANGLE = 60.0
#: Texels every map reaches beyond what it must cover (PCF5's radius and one more).
MARGIN_TEXELS = 4
#: Bytes and number of maps a ShadowCache keeps (least recently used go first).
CACHE_BYTES = 512 << 20
CACHE_MAPS = 8
#: Maps a ShadowCache keeps per light slot (a moving light's current and last).
SLOT_MAPS = 2
#: Evicted maps a ShadowCache keeps for the memory of new ones.
SPARE_MAPS = 2
#: Every map comes with the least and greatest texel of each block of
#: 2**BOUNDS_SHIFT x 2**BOUNDS_SHIFT texels, widened by BOUNDS_RADIUS texels
#: (the widest filter's) on each side (abi.SHADOW "bounds"): a point whose
#: depth less its bias is at most the least is lit by every tap of its
#: filter, one beyond the greatest by none, and the lookup reads two values
#: instead of (2r + 1)^2 (kernels/shadow.h).  Only where a point lies
#: between are the taps read.
BOUNDS_SHIFT = 4
BOUNDS_RADIUS = max(FILTERS.values())
#: Face order of a cube map (abi.SHADOW "faces"): world axes +x -x +y -y +z -z.
CUBE_AXES = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def check_switch(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValidationError(f"{name}: expected true or false, got {value!r}")     # a scene file's words too
    return bool(value)


def check_map_size(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not MIN_MAP_SIZE <= value <= MAX_MAP_SIZE or value & (value - 1):
        raise ValidationError(f"{name}: expected a power of two in [{MIN_MAP_SIZE}, {MAX_MAP_SIZE}] "
                              f"(texels per side), got {value!r}")
    return int(value)


def check_filter(name: str, value) -> str:
    if not isinstance(value, str) or value not in FILTERS:
        raise ValidationError(f"{name}: expected one of {', '.join(map(repr, FILTERS))}, got {value!r}")
    return value


@dataclass(frozen=True)
class ShadowSpec:
    """The map one light gets: kind 'spot' (perspective), 'cube' or
    'directional' (orthographic); size: texels per side; filter: a FILTERS name."""
    kind: str
    size: int
    filter: str

    @property
    def faces(self) -> int:
        return 6 if self.kind == "cube" else 1

    @property
    def radius(self) -> int:
        return FILTERS[self.filter]

    def describe(self, light) -> str:
        if self.kind == "cube":
            return f"{light.kind} cube 6×{self.size}²"
        return f"{light.kind} {self.size}²"


def spec_of(light, size: int = DEFAULT_MAP_SIZE, filter: str = DEFAULT_FILTER) -> ShadowSpec | None:
    """The map of light (None: it casts no shadows); size and filter are the
    render's, which the light's own shadow_map and shadow_filter override."""
    if not getattr(light, "shadows", False):
        return None
    size = light.shadow_map or size
    filt = light.shadow_filter or filter
    if light.directional:
        kind = "directional"
    elif light.kind == "spot" and light.cutoff <= MAX_SPOT_MAP_HALF_ANGLE:
        kind = "spot"
    else:
        kind = "cube"
    return ShadowSpec(kind, size, filt)


def describe(lights, specs) -> str:
    """The plan's reason for shadows on: '2 lights; spot 2048², point cube 6×1024²; pcf3'."""
    used = [(lt, s) for lt, s in zip(lights, specs) if s is not None]
    filters = sorted({s.filter for _, s in used}, key=list(FILTERS).index)
    n = len(used)
    return (f"{n} light{'' if n == 1 else 's'}; " + ", ".join(s.describe(lt) for lt, s in used)
            + "; " + ", ".join(filters))


# -- the maps -----------------------------------------------------------------

@dataclass(frozen=True)
class _Face:
    """One map face: world -> clip (4, 4) for the rasterizer, its near and far
    planes and whether it is a perspective projection."""
    world_to_view: np.ndarray
    projection: np.ndarray
    near: float
    far: float
    perspective: bool


def world_spheres(objects) -> np.ndarray:
    """(n, 4) float64 world-space bounding spheres of objects (culling.bounding_spheres, no view)."""
    return culling.bounding_spheres(objects, np.eye(4))


def _up_for(axis: np.ndarray) -> np.ndarray:
    return np.array([0.0, 0.0, 1.0]) if abs(axis[1]) > 0.9 else np.array([0.0, 1.0, 0.0])


def _near_far(position: np.ndarray, spheres: np.ndarray) -> tuple[float, float]:
    """A perspective map's planes from a light at position: far beyond every
    object, near before the nearest (bounding spheres), not below far * 1e-4
    (the float32 window depth's resolution; clshade.raster)."""
    dist = np.linalg.norm(spheres[:, :3] - position, axis=1)
    far = float(np.max(dist + spheres[:, 3])) * 1.01 + 1e-6
    nearest = float(np.min(np.maximum(dist - spheres[:, 3], 0.0)))
    return max(0.5 * nearest, far * 1e-4), far


def _faces(light, spec: ShadowSpec, spheres: np.ndarray, receivers: np.ndarray) -> list:
    """The map faces of light: world -> light view and projection of each."""
    margin = 1.0 + 2.0 * MARGIN_TEXELS / spec.size
    if spec.kind == "directional":
        towards = np.asarray(light.position[:3], float)
        towards = towards / np.linalg.norm(towards)
        recv = receivers if len(receivers) else spheres
        lo = np.min(recv[:, :3] - recv[:, 3:], axis=0)
        hi = np.max(recv[:, :3] + recv[:, 3:], axis=0)
        centre = 0.5 * (lo + hi)
        # the light's eye before every caster: the farthest object point along the light
        ahead = float(np.max((spheres[:, :3] - centre) @ towards + spheres[:, 3]))
        behind = float(np.max((centre - recv[:, :3]) @ towards + recv[:, 3]))
        depth = max(ahead, 0.0) + max(behind, 0.0)
        gap = 0.01 * depth + 1e-6
        eye = centre + towards * (max(ahead, 0.0) + gap)
        view = transforms.look_at(eye, centre, _up_for(towards))
        local = transforms.transform_points(view, recv[:, :3])
        half = float(np.max(np.maximum(np.abs(local[:, 0]), np.abs(local[:, 1])) + recv[:, 3])) * margin
        half = half if half > 0 else 1.0        # a scene of zero extent (a point): any map covers it
        near, far = 0.5 * gap, depth + 2.0 * gap
        return [_Face(view, transforms.orthographic(half, 1.0, near, far), near, far, False)]
    position = np.asarray(light.position[:3], float)
    near, far = _near_far(position, spheres)
    if spec.kind == "spot":
        axis = np.asarray(light.direction, float)
        half = max(light.cutoff, 1.0)
        fov = 2.0 * np.degrees(np.arctan(np.tan(np.radians(half)) * margin))
        view = transforms.look_at(position, position + axis, _up_for(axis))
        return [_Face(view, transforms.perspective(fov, 1.0, near, far), near, far, True)]
    fov = 2.0 * np.degrees(np.arctan(margin))
    out = []
    for axis in CUBE_AXES:
        axis = np.asarray(axis, float)
        view = transforms.look_at(position, position + axis, _up_for(axis))
        out.append(_Face(view, transforms.perspective(fov, 1.0, near, far), near, far, True))
    return out


def world_geometry(objects) -> SceneGeometry:
    """Every object's faces in world space, for rasterizing from a light
    (no hidden faces: the light sees other faces than the camera)."""
    verts, faces, offset = [], [], 0
    for obj in objects:
        verts.append(transforms.transform_points(obj.model, obj.mesh.vertices))
        faces.append(obj.mesh.faces + offset)
        offset += obj.mesh.n_vertices
    v = np.concatenate(verts)
    f = np.concatenate(faces).astype(np.int32)
    return SceneGeometry(vertices=v, vertex_normals=np.zeros_like(v), faces=f,
                         face_material=np.zeros(len(f), np.int32), vertex_material=np.zeros(len(v), np.int32),
                         materials=())


#: A mesh counts as flat when no vertex is farther than this times its
#: bounding radius from its plane (rounding of the model matrix is far below).
FLAT_TOLERANCE = 1e-9


def flat_planes(objects, geometry: SceneGeometry) -> list:
    """Per object, None or, where all its vertices lie in one world plane
    (within FLAT_TOLERANCE), (unit normal (3,), offset, lo, hi): the plane
    normal . x = offset and the least and greatest of normal . v - offset
    over the other objects' vertices v (their faces lie between);
    geometry: world_geometry(objects)."""
    out, start, spans = [], 0, []
    for obj in objects:
        spans.append((start, start + obj.mesh.n_vertices))
        start += obj.mesh.n_vertices
    v_all = geometry.vertices
    for k, (a, b) in enumerate(spans):
        v = v_all[a:b]
        centre = v.mean(axis=0)
        d = v - centre
        radius = float(np.sqrt((d * d).sum(axis=1).max()))
        _, vectors = np.linalg.eigh(d.T @ d)
        normal = vectors[:, 0]                      # the direction of least spread
        if not radius > 0 or float(np.abs(d @ normal).max()) > FLAT_TOLERANCE * radius:
            out.append(None)
            continue
        offset = float(normal @ centre)
        others = np.concatenate([v_all[:a], v_all[b:]]) @ normal - offset
        lo, hi = (float(others.min()), float(others.max())) if others.size else (0.0, 0.0)
        out.append((normal, offset, lo, hi))
    return out


def _turned_away(normal, offset, size, viewpoint, directional: bool) -> np.ndarray:
    """(M,) bool: faces (clshade.topology.outward_planes' normal (M, 3),
    offset, size (M,)) turned away from a viewpoint by more than rounding
    can explain: a point (3,), or for directional a direction of travel (3,)
    (clshade.geometry.hidden_back_faces' tests).  Compiled where it can be
    (the same float64 operations in the same order: the same answer)."""
    scale = float(np.linalg.norm(viewpoint)) if directional else 1.0 + float(np.linalg.norm(viewpoint))
    compiled = _compiled()
    if compiled is not None:
        out = np.empty(normal.shape[0], np.bool_)
        compiled.turned_away(normal, offset, size, np.asarray(viewpoint, np.float64), scale, directional, out)
        return out
    dot = _dot3(normal, viewpoint)
    return (dot if directional else offset - dot) > 1e-9 * size * scale


def _compiled():
    """clshade.raster_depth where the compiled rasterizer can be used, else None."""
    from . import raster
    if raster._compiled_backend(np.float32, False) is None:
        return None
    from . import raster_depth
    return raster_depth


def left_out_faces(objects, light, spheres: np.ndarray, faces: list, planes: list) -> np.ndarray | None:
    """(F,) bool over world_geometry(objects)'s faces: those the maps of
    light need not hold, or None where every face is needed.  Two kinds:

    - faces turned away from the light of a mesh that bounds a solid
      (Mesh.outward_planes), when the light is outside the solid and every
      point of the object a map face sees lies beyond that face's near
      plane: every ray from the light then meets a face of the solid turned
      towards it before any turned away (clshade.geometry.hidden_back_faces'
      argument, the light as the viewer), so the map's nearest depths are
      those of the faces kept (up to an exact tie).  This halves a closed
      mesh's triangles;
    - every face of a flat object (planes: flat_planes) when the light is
      off its plane and every other object's vertices lie on the light's
      side of it (or on it): the object then stands between the light and
      nothing, and casts no shadow (a floor under the scene).  Its own
      points are lit where no other caster covers them, as before.

    Neither depends on the camera: a map stays valid for every view.
    spheres: (n, 4) world bounding spheres of objects; faces: the map's _Face list."""
    masks, any_left = [], False
    if light.directional:
        travel = -np.asarray(light.position[:3], float)     # rays from the light, towards the scene
    else:
        position = np.asarray(light.position[:3], float)
        # a point inside a face's view frustum at distance r from the light has depth >= r cos(diagonal)
        diag = 1.0 / np.sqrt(1.0 + 2.0 * max(1.0 / f.projection[1, 1] for f in faces) ** 2)
        near = max(f.near for f in faces)
    for obj, sphere, plane in zip(objects, spheres, planes):
        mask = None
        if plane is not None:
            normal, offset, lo, hi = plane
            side = -float(normal @ travel) if light.directional else float(normal @ position) - offset
            # touching the plane is fine: a point on it is not behind it
            touch = FLAT_TOLERANCE * (sphere[3] + abs(offset))
            if (side > touch and lo >= -touch) or (side < -touch and hi <= touch):
                mask = np.ones(obj.mesh.n_faces, bool)
        outward = obj.mesh.outward_planes
        if mask is None and outward is not None:
            normal, offset, size = outward
            to_model = np.linalg.inv(obj.model)
            if light.directional:
                mask = _turned_away(normal, offset, size, to_model[:3, :3] @ travel, True)
            elif (np.linalg.norm(sphere[:3] - position) - sphere[3]) * diag > near * (1.0 + 1e-6):
                e = transforms.transform_points(to_model, position[None, :])[0]
                mask = _turned_away(normal, offset, size, e, False)
        any_left |= mask is not None
        masks.append(np.zeros(obj.mesh.n_faces, bool) if mask is None else mask)
    return np.concatenate(masks) if any_left else None


def linear_depth(window: np.ndarray, covered: np.ndarray, face: _Face) -> np.ndarray:
    """The rasterizer's window depth (float32 in [0, 1]) as depth along the
    face's axis (world units), float32; SHADOW_FAR where nothing is covered."""
    n, f = face.near, face.far
    d = window.astype(np.float64)          # in place from here: maps have millions of texels
    d *= f - n
    if face.perspective:                   # window depth z_w = (z_ndc + 1) / 2: d = f n / (f - z_w (f - n))
        np.subtract(f, d, out=d)
        np.divide(f * n, d, out=d)
    else:                                  # d = n + z_w (f - n)
        d += n
    out = d.astype(np.float32)
    out[~covered] = abi.SHADOW_FAR
    return out


def render_map(geometry: SceneGeometry, faces: list, size: int, rasterizer: str, hidden=None,
               out: np.ndarray | None = None, extents: np.ndarray | None = None) -> np.ndarray:
    """(faces, size, size) float32 depth maps of world geometry, one per
    face (written into out where given); hidden: (F,) bool faces left out,
    or None; extents: None, or (faces, size, 2) int32 that gets per face
    and row the first and last column that may hold a covered texel (every
    other texel of the row holds SHADOW_FAR; the whole row where the numpy
    rasterizer made the map).  The compiled rasterizer's depth-only scan
    (clshade.raster_depth) writes the maps directly; the numpy rasterizer
    (or where numba cannot be used) makes G-buffers and linear_depth
    converts them: the same maps, bit for bit."""
    from . import raster
    if out is None:
        out = np.empty((len(faces), size, size), np.float32)
    compiled = rasterizer == "numba" and raster._compiled_backend(np.float32, False) is not None
    if compiled:
        from . import raster_depth
    for i, face in enumerate(faces):
        matrix = face.projection @ face.world_to_view
        if compiled:
            raster_depth.depth_map(geometry.vertices, matrix, geometry.faces, hidden, size, size, out[i],
                                   raster_depth.PERSPECTIVE if face.perspective else raster_depth.ORTHOGRAPHIC,
                                   face.near, face.far, abi.SHADOW_FAR,
                                   extent=None if extents is None else extents[i])
            continue
        geom = geometry if hidden is None else dataclasses.replace(geometry, hidden_faces=hidden)
        gb = raster.rasterize(geom, matrix, size, size, barycentrics=False, attributes=False, backend=rasterizer)
        out[i] = linear_depth(gb.depth, gb.face_id >= 0, face)
        if extents is not None:
            extents[i] = (0, size - 1)
    return out


def map_bounds(maps: np.ndarray, extents: np.ndarray, out: np.ndarray) -> bool:
    """Each face's block bounds (BOUNDS_SHIFT, BOUNDS_RADIUS) into out
    (faces, n, n, 2) float32, n = size >> BOUNDS_SHIFT: (least, greatest)
    texel of the widened block, from maps (faces, size, size) float32 and
    render_map's extents.  False (out untouched) where numba cannot be used:
    the lookups then read every tap."""
    compiled = _compiled()
    if compiled is None:
        return False
    size = maps.shape[1]
    n = size >> BOUNDS_SHIFT
    row_lo, row_hi = np.empty((size, n), np.float32), np.empty((size, n), np.float32)
    for i in range(maps.shape[0]):
        compiled.block_bounds(maps[i], extents[i], np.float32(abi.SHADOW_FAR), BOUNDS_SHIFT, BOUNDS_RADIUS,
                              row_lo, row_hi, out[i])
    return True


def _layout(n_faces: int, size: int) -> tuple:
    """(texels of the maps, reals of their bounds, reals in all: a multiple
    of 256, so that the next light's maps start at an offset abi.SHADOW can
    hold) of a light's maps."""
    n_map = n_faces * size * size
    n_bounds = n_faces * (size >> BOUNDS_SHIFT) ** 2 * 2
    return n_map, n_bounds, -(-(n_map + n_bounds) // 256) * 256


def _record(spec: ShadowSpec, faces: list, offset: int, view: np.ndarray, light, bounds: int = 0) -> np.ndarray:
    """One abi.SHADOW record (float64): eye-space points to each face's (x,
    y, depth, w); bounds: BOUNDS_SHIFT where the maps have their bounds, else 0."""
    S = abi.SHADOW
    rec = np.zeros(S.stride)
    rec[S["offset"]] = offset // 256
    rec[S["bounds"]] = bounds
    rec[S["size"]] = spec.size
    rec[S["faces"]] = len(faces)
    rec[S["radius"]] = spec.radius
    eye_to_world = np.linalg.inv(view)
    rec[S.slice("to_world")] = eye_to_world[:3, :3].reshape(-1)
    if not light.directional:
        rec[S.slice("centre")] = (view @ np.asarray(light.position))[:3]
    face = faces[0]
    if face.perspective:      # the map spans tan(half-angle) * depth on either side
        rec[S.slice("texel")] = (0.0, 2.0 / (face.projection[1, 1] * spec.size))
    else:
        rec[S.slice("texel")] = (2.0 / (face.projection[1, 1] * spec.size), 0.0)
    mats = []
    for face in faces:
        clip = face.projection @ face.world_to_view
        m = np.stack([clip[0], clip[1], -face.world_to_view[2], clip[3]]) @ eye_to_world
        mats.append(m.reshape(-1))
    rec[S["matrix"]:S["matrix"] + 16 * len(faces)] = np.concatenate(mats)
    return rec


class ShadowCache:
    """Shadow maps kept between frames (thread-safe), made by the host
    rasterizer where none fits: at most max_maps maps and max_bytes bytes,
    and SLOT_MAPS per light slot (the light's index in the frame's lights),
    the least recently used going first.  A moving light makes a new map
    every frame: its slot's least recently used map is evicted before the
    new one is made, whose memory it then gives where nothing refers to it
    any more (a fresh array's first touch costs a page fault per page, which
    on a virtual machine can cost more than rasterizing the map).  made:
    maps rasterized so far (the tests read it); made_s: seconds spent making
    them (wall clock, on whichever thread made them: make_maps)."""

    def __init__(self, max_bytes: int = CACHE_BYTES, max_maps: int = CACHE_MAPS):
        self.max_bytes = int(max_bytes)
        self.max_maps = max(1, int(max_maps))
        self._maps: OrderedDict = OrderedDict()
        self._world_cache = None        # (objects, SceneGeometry, flat_planes) of the last scene
        self._spare: list = []          # evicted maps, for the memory of new ones
        self._lock = threading.Lock()
        self.made = 0
        self.made_s = 0.0

    def _world(self, objects) -> tuple:
        """(world_geometry(objects), flat_planes) of objects, kept for the next frame."""
        if self._world_cache is not None and _same_objects(self._world_cache[0], objects):
            return self._world_cache[1:]
        geometry = world_geometry(objects)
        self._world_cache = (objects, geometry, flat_planes(objects, geometry))
        return self._world_cache[1:]

    def frame(self, scene, lights, specs, aspect: float, rasterizer: str, real) -> tuple:
        """(records (max(n, 1), SHADOW.stride), maps (M,)), both in real, for
        the kernel's lights (lights, specs: plan.lights and plan.shadows)."""
        objects = scene.objects
        view = scene.camera.view
        spheres = world_spheres(objects)
        frustum = culling.camera_frustum(scene.camera, aspect)
        visible = culling.spheres_in_frustum(culling.object_spheres(scene), frustum)
        receivers = spheres[visible]
        records = np.zeros((max(len(lights), 1), abi.SHADOW.stride))
        parts, offset = [], 0
        with self._lock:
            for k, (light, spec) in enumerate(zip(lights, specs)):
                if spec is None:
                    continue
                faces = _faces(light, spec, spheres, receivers)
                block, bounds = self._map(objects, light, spec, faces, rasterizer, spheres, k)
                records[k] = _record(spec, faces, offset, view, light, bounds)
                parts.append(block)
                offset += block.size
        maps = parts[0] if len(parts) == 1 else np.concatenate(parts) if parts else np.zeros(1, np.float32)
        return records.astype(real), maps.astype(real, copy=False)

    def _map(self, objects, light, spec, faces, rasterizer, spheres, slot: int = 0) -> tuple:
        """(the light's maps and their bounds, (R,) float32 as _layout lays
        them out; BOUNDS_SHIFT where the bounds were made, else 0), kept or made."""
        key = (spec.kind, spec.size, rasterizer, light.position, getattr(light, "direction", None),
               getattr(light, "cutoff", None),
               tuple(np.concatenate([f.world_to_view.reshape(-1), f.projection.reshape(-1)]).tobytes()
                     for f in faces))
        for k, (objs, block, _, bounds) in self._maps.items():
            if k[0] == key and _same_objects(objs, objects):
                self._maps.move_to_end(k)
                return block, bounds
        n_map, n_bounds, length = _layout(len(faces), spec.size)
        nbytes = 4 * length
        # room first, so that the new map can take the memory of one evicted now
        same_slot = [k for k, entry in self._maps.items() if entry[2] == slot]
        for k in same_slot[:max(len(same_slot) - (SLOT_MAPS - 1), 0)]:
            self._spare.append(self._maps.pop(k)[1])
        total = sum(entry[1].nbytes for entry in self._maps.values())
        while self._maps and (total + nbytes > self.max_bytes or len(self._maps) >= self.max_maps):
            _, (_, old, _, _) = self._maps.popitem(last=False)
            total -= old.nbytes
            self._spare.append(old)
        t0 = time.perf_counter()
        geometry, planes = self._world(objects)
        block = self._buffer(length)
        maps = block[:n_map].reshape(len(faces), spec.size, spec.size)
        extents = np.empty((len(faces), spec.size, 2), np.int32)
        render_map(geometry, faces, spec.size, rasterizer, left_out_faces(objects, light, spheres, faces, planes),
                   out=maps, extents=extents)
        n = spec.size >> BOUNDS_SHIFT
        made = map_bounds(maps, extents, block[n_map:n_map + n_bounds].reshape(len(faces), n, n, 2))
        bounds = BOUNDS_SHIFT if made else 0
        del self._spare[:-SPARE_MAPS]
        self.made += 1
        self.made_s += time.perf_counter() - t0
        self._maps[(key, id(block))] = (objects, block, slot, bounds)
        return block, bounds

    def _buffer(self, length: int) -> np.ndarray:
        """A (length,) float32 array for a new map: an evicted map's that
        nobody holds any more (a frame may still: a zero-copy device buffer
        wraps the array itself), or a new one."""
        for i in range(len(self._spare)):
            if self._spare[i].shape == (length,) and _arrays._is_free(self._spare, i):
                return self._spare.pop(i)
        return _arrays.aligned_empty((length,), np.float32)     # aligned: see clshade.arrays


def _same_objects(a, b) -> bool:
    """Whether two object tuples hold the same meshes at the same places
    (meshes are immutable: the same object is the same geometry)."""
    return len(a) == len(b) and all(x.mesh is y.mesh and np.array_equal(x.model, y.model) for x, y in zip(a, b))


# Threads that make a frame's maps while the frame goes on ({"pid", "pool"}):
# a map needs the scene and the lights only, so it is rasterized while the
# G-buffer is, whose serial parts (eye-space geometry, the Python between its
# compiled passes) leave a core idle.  The map's own passes run on the
# rasterizer's shared pool, as the G-buffer's do.
_MAKERS: dict = {}
_MAKERS_LOCK = threading.Lock()
MAKER_THREADS = 2       # frames of different renderers (or threads) make their maps side by side


def make_maps(cache: ShadowCache, scene, lights, specs, aspect: float, rasterizer: str, real) -> Future:
    """cache.frame(scene, lights, specs, aspect, rasterizer, real) started on
    a maker thread: a Future of its (records, maps).  A new pool after a
    fork (the child has none of the parent's threads)."""
    with _MAKERS_LOCK:
        if _MAKERS.get("pid") != os.getpid():
            _MAKERS["pid"] = os.getpid()
            _MAKERS["pool"] = ThreadPoolExecutor(MAKER_THREADS, thread_name_prefix="clshade-shadow-maps")
        pool = _MAKERS["pool"]
    return pool.submit(cache.frame, scene, lights, specs, aspect, rasterizer, real)

