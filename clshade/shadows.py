"""Shadow maps: which lights cast shadows, their maps made on the host, packed for the kernels.

A light with ``shadows=True`` gets, on the host and with the G-buffer's own
rasterizer (depth only, both sides of every face, no hidden-face skipping:
the light sees faces the camera does not):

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
geometry reuses them.
"""
from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from . import abi, culling, transforms
from .errors import ValidationError
from .geometry import SceneGeometry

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
#: Bytes of maps a ShadowCache keeps (least recently used go first).
CACHE_BYTES = 512 << 20
#: Face order of a cube map (abi.SHADOW "faces"): world axes +x -x +y -y +z -z.
CUBE_AXES = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))


def check_switch(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise ValidationError(f"{name}: expected true or false, got {value!r}")
    return bool(value)


def check_map_size(name: str, value) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not MIN_MAP_SIZE <= value <= MAX_MAP_SIZE or value & (value - 1):
        raise ValidationError(f"{name}: expected a power of two in [{MIN_MAP_SIZE}, {MAX_MAP_SIZE}] "
                              f"(texels per side), got {value!r}")
    return int(value)


def check_filter(name: str, value) -> str:
    if value not in FILTERS:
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


def render_map(geometry: SceneGeometry, faces: list, size: int, rasterizer: str) -> np.ndarray:
    """(faces, size, size) float32 depth maps of world geometry, one per face."""
    from .raster import rasterize
    out = np.empty((len(faces), size, size), np.float32)
    for i, face in enumerate(faces):
        gb = rasterize(geometry, face.projection @ face.world_to_view, size, size,
                       barycentrics=False, attributes=False, backend=rasterizer)
        out[i] = linear_depth(gb.depth, gb.face_id >= 0, face)
    return out


def _record(spec: ShadowSpec, faces: list, offset: int, view: np.ndarray, light) -> np.ndarray:
    """One abi.SHADOW record (float64): eye-space points to each face's (x, y, depth, w)."""
    S = abi.SHADOW
    rec = np.zeros(S.stride)
    rec[S["offset"]] = offset // 256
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
    rasterizer where none fits.  made: maps rasterized so far (the tests read it)."""

    def __init__(self, max_bytes: int = CACHE_BYTES):
        self.max_bytes = int(max_bytes)
        self._maps: OrderedDict = OrderedDict()
        self._geometry = None           # (objects, SceneGeometry) of the last scene
        self._lock = threading.Lock()
        self.made = 0

    def _world(self, objects) -> SceneGeometry:
        if self._geometry is not None and _same_objects(self._geometry[0], objects):
            return self._geometry[1]
        geometry = world_geometry(objects)
        self._geometry = (objects, geometry)
        return geometry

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
                depth = self._map(objects, light, spec, faces, rasterizer)
                records[k] = _record(spec, faces, offset, view, light)
                parts.append(depth.reshape(-1))
                offset += depth.size
        maps = parts[0] if len(parts) == 1 else np.concatenate(parts) if parts else np.zeros(1, np.float32)
        return records.astype(real), maps.astype(real, copy=False)

    def _map(self, objects, light, spec, faces, rasterizer) -> np.ndarray:
        key = (spec.kind, spec.size, rasterizer, light.position, getattr(light, "direction", None),
               getattr(light, "cutoff", None),
               tuple(np.concatenate([f.world_to_view.reshape(-1), f.projection.reshape(-1)]).tobytes()
                     for f in faces))
        for k, (objs, depth) in self._maps.items():
            if k[0] == key and _same_objects(objs, objects):
                self._maps.move_to_end(k)
                return depth
        depth = render_map(self._world(objects), faces, spec.size, rasterizer)
        self.made += 1
        self._maps[(key, id(depth))] = (objects, depth)
        total = sum(d.nbytes for _, d in self._maps.values())
        while total > self.max_bytes and len(self._maps) > 1:
            _, (_, old) = self._maps.popitem(last=False)
            total -= old.nbytes
        return depth


def _same_objects(a, b) -> bool:
    """Whether two object tuples hold the same meshes at the same places
    (meshes are immutable: the same object is the same geometry)."""
    return len(a) == len(b) and all(x.mesh is y.mesh and np.array_equal(x.model, y.model) for x, y in zip(a, b))
