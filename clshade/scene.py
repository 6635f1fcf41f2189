"""The scene model, in world space: meshes, materials, lights, camera.

All classes validate their arguments on construction (see
:mod:`clshade.validate`) and are immutable afterwards.  Colours are RGBA
(an RGB triple gets alpha 1: opaque by default), positions are float64.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import abi
from . import arrays as _arrays
from . import normals as _normals
from . import topology as _topology
from . import transforms
from . import validate as v
from .errors import ValidationError


class Mesh:
    """A triangle mesh.

    vertices: (N, 3) float (float32 or float64 accepted, stored float64), finite.
    faces: (M, 3) integer vertex indices in [0, N).
    vertex_normals: optional (N, 3) normals to use instead of Gouraud's averages.
    face_normals: optional (M, 3) normals for flat shading instead of the
    triangles' Newell normals (e.g. the normal of the polygon a triangle came from).
    """

    def __init__(self, vertices, faces, *, vertex_normals=None, face_normals=None):
        self.vertices = v.finite_array("vertices", vertices, (None, 3))
        if self.vertices.shape[0] == 0:
            raise ValidationError("vertices: expected at least one vertex, got an empty array")
        f = v.as_array("faces", faces)
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValidationError(f"faces: expected shape (M, 3) of vertex indices, got {f.shape}")
        if f.shape[0] == 0:
            raise ValidationError("faces: expected at least one triangle, got an empty array")
        if not np.issubdtype(f.dtype, np.integer):
            raise ValidationError(f"faces: expected an integer dtype, got {f.dtype}")
        if f.min() < 0 or f.max() >= self.vertices.shape[0]:
            bad = f.min() if f.min() < 0 else f.max()
            raise ValidationError(
                f"faces: vertex indices must lie in [0, {self.vertices.shape[0]}), found {int(bad)}")
        # int32, in memory aligned as a device's zero-copy buffers want it (clshade.arrays): Intel's
        # CPU runtime copies a misaligned host array on every frame that uploads it (the 518k
        # sphere's faces took 3 ms of each of its frames), where an aligned one is wrapped as it is
        self.faces = _arrays.aligned_empty(f.shape, np.int32)
        self.faces[...] = f
        self._given_vertex_normals = None if vertex_normals is None else \
            v.finite_array("vertex_normals", vertex_normals, (self.vertices.shape[0], 3))
        self._given_face_normals = None if face_normals is None else \
            v.finite_array("face_normals", face_normals, (self.faces.shape[0], 3))
        # (N,) int64 or None: the vertex that stands for each vertex's position
        # in topology (set by with_creases, whose split edges are still shared)
        self._welded = None

    @property
    def n_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def n_faces(self) -> int:
        return self.faces.shape[0]

    @cached_property
    def face_normals(self) -> np.ndarray:
        """(M, 3) float64 unit face normals (Newell unless given); zero for degenerate faces."""
        if self._given_face_normals is not None:
            return _normals.unit_rows(self._given_face_normals)
        return _normals.newell_face_normals(self.vertices, self.faces)

    @cached_property
    def vertex_normals(self) -> np.ndarray:
        """(N, 3) float64 unit vertex normals (given, or the average of adjacent face normals)."""
        if self._given_vertex_normals is not None:
            return _normals.unit_rows(self._given_vertex_normals)
        own = self.face_normals if self._given_face_normals is None else \
            _normals.newell_face_normals(self.vertices, self.faces)
        return _normals.vertex_normals(self.n_vertices, self.faces, own)

    @cached_property
    def face_centroids(self) -> np.ndarray:
        """(M, 3) float64 centroids of the faces, model space (flat shading
        lights each face there; cached: a frame only transforms them)."""
        v, f = self.vertices, self.faces
        return (v[f[:, 0]] + v[f[:, 1]] + v[f[:, 2]]) / 3.0

    @cached_property
    def outward_signs(self) -> np.ndarray | None:
        """(M,) int8: +1 where a face's counter-clockwise normal points out of
        the solid the mesh bounds, -1 where it points in; None unless the mesh
        is a closed, consistently oriented surface (see clshade.topology).
        Lets the rasterizer skip back faces it cannot see."""
        faces = self.faces if self._welded is None else self._welded[self.faces]
        return _topology.outward_signs(self.vertices, faces)

    @cached_property
    def outward_planes(self):
        """The faces' planes with outward normals (clshade.topology.outward_planes),
        or None where outward_signs is None: back faces then are a plane test
        against the viewpoint in model space."""
        signs = self.outward_signs
        return None if signs is None else _topology.outward_planes(self.vertices, self.faces, signs)

    @cached_property
    def digest(self) -> bytes:
        """16 bytes identifying the mesh's content (vertices, faces, given
        normals), computed once: a G-buffer records it to know which geometry
        it shows (clshade.render.GeometryKey)."""
        h = hashlib.blake2b(digest_size=16)
        for a in (self.vertices, self.faces, self._given_vertex_normals, self._given_face_normals):
            h.update(b"-" if a is None else np.ascontiguousarray(a).view(np.uint8).reshape(-1))
        return h.digest()

    @cached_property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi): (3,) float64 corners of the axis-aligned bounding box of the vertices."""
        return self.vertices.min(axis=0), self.vertices.max(axis=0)

    def with_creases(self, angle) -> "Mesh":
        """A copy with its vertices split where adjacent faces meet at more than
        angle degrees (in [0, 180]; clshade.creases): flat faces stay flat,
        curved ones smooth.  Vertex normals are the normalised sums of each
        smooth fan's unit face normals (Newell, as for vertex_normals; given
        vertex normals are not used); face normals, face order and positions
        are kept.  The result stays closed (outward_signs) where this mesh
        is, judged by positions, so hidden back faces are still skipped."""
        from . import creases
        angle = creases.check_angle("angle", angle)
        own = self.face_normals if self._given_face_normals is None else \
            _normals.newell_face_normals(self.vertices, self.faces)
        source, faces, normals, welded = creases.split(self.vertices, self.faces, own, angle)
        mesh = Mesh(self.vertices[source], faces, vertex_normals=normals, face_normals=self._given_face_normals)
        mesh._welded = welded
        return mesh

    def __repr__(self) -> str:
        return f"Mesh(n_vertices={self.n_vertices}, n_faces={self.n_faces})"


#: Exponents below this are taken as 0: a float32 kernel cannot hold them, and
#: x^tiny differs from x^0 at x = 0 (0 versus 1), so every build must agree.
MIN_EXPONENT = 1e-30


def _exponent(name: str, value) -> float:
    e = v.scalar(name, value, minimum=0.0, maximum=1e30)   # float32 must hold it
    return 0.0 if e < MIN_EXPONENT else e


@dataclass(frozen=True)
class Material:
    """Phong material: RGBA reflectivities and the specular exponent (the lecture's defaults).

    The output alpha of a lit point is the diffuse alpha."""
    ambient: tuple = (0.2, 0.2, 0.2, 1.0)
    diffuse: tuple = (1.0, 0.8, 0.0, 1.0)
    specular: tuple = (1.0, 1.0, 1.0, 1.0)
    shininess: float = 100.0

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular"):
            object.__setattr__(self, name, tuple(v.rgba(name, getattr(self, name)).tolist()))
        object.__setattr__(self, "shininess", _exponent("shininess", self.shininess))


def _attenuation(value) -> tuple:
    att = v.vector("attenuation", value, 3)
    if np.any(att > 1e30):
        raise ValidationError(f"attenuation: coefficients must be <= 1e30 (float32 must hold them), got {tuple(att.tolist())}")
    if np.any(att < 0):
        raise ValidationError(f"attenuation: (kc, kl, kq) must be >= 0, got {tuple(att.tolist())}")
    if not np.any(att > 0):
        raise ValidationError("attenuation: (kc, kl, kq) must not all be 0 (1/0 light); use (1, 0, 0) for none")
    return tuple(att.tolist())


def _homogeneous(name: str, value) -> np.ndarray:
    p = v.vector(name, value, (3, 4))
    if p.shape[0] == 3:
        p = np.append(p, 1.0)
    w = p[3]
    if w != 0:
        with np.errstate(over="ignore"):
            p = np.append(p[:3] / w, 1.0)      # a point: store it with w = 1
        if not np.all(np.isfinite(p)):
            raise ValidationError(f"{name}: x/w overflows; w = {w:g} is too small")
    elif not np.any(np.abs(p[:3]) > abi.GEOM_EPS):
        # the kernels take a vector whose components are all this small to have no direction
        raise ValidationError(f"{name}: a directional light (w = 0) needs a non-zero direction (a component "
                              f"above {abi.GEOM_EPS:g} in magnitude), got {tuple(float(c) for c in p[:3])}")
    v.bounded_coordinates(name, p[:3])
    return p


def _range(value, directional: bool):
    if value is None:
        return None
    # from the kernels' GEOM_EPS up: a smaller range would round to 0 in float32, which the
    # kernels read as "no range", and the window's d / range is taken with range >= GEOM_EPS
    r = v.scalar("range", value, minimum=abi.GEOM_EPS, maximum=1e18)
    if directional:
        raise ValidationError("range: a directional light (w = 0) has no position to measure a range from")
    return r


def _shadow_fields(light) -> None:
    """Check a light's shadows, shadow_map and shadow_filter (clshade.shadows
    says what they mean); None leaves the size or filter to the render."""
    from . import shadows
    object.__setattr__(light, "shadows", shadows.check_switch("shadows", light.shadows))
    if light.shadow_map is not None:
        object.__setattr__(light, "shadow_map", shadows.check_map_size("shadow_map", light.shadow_map))
    if light.shadow_filter is not None:
        object.__setattr__(light, "shadow_filter", shadows.check_filter("shadow_filter", light.shadow_filter))


@dataclass(frozen=True)
class PointLight:
    """A point light (w = 1) or directional light (w = 0) in homogeneous world coordinates.

    position: 3 or 4 numbers; 3 means w = 1.  A directional light's xyz points
    towards the light.  attenuation: (kc, kl, kq) of 1 / (kc + kl d + kq d^2),
    ignored for directional lights.  range: None (the light reaches
    everywhere) or a distance r > 0 beyond which the light, ambient included,
    contributes nothing; inside, it is weighted by the smooth window
    clamp(1 - (d/r)^4, 0, 1)^2.  Range-limited lights can be culled per tile.
    shadows: the light casts shadows (a cube map for a point light, an
    orthographic map for a directional one; clshade.shadows); shadow_map
    (texels per side, a power of two in [16, 8192]) and shadow_filter
    ("none", "pcf3", "pcf5") override the render's, None takes them."""
    position: tuple
    ambient: tuple = (0.2, 0.2, 0.2, 1.0)
    diffuse: tuple = (1.0, 1.0, 1.0, 1.0)
    specular: tuple = (1.0, 1.0, 1.0, 1.0)
    attenuation: tuple = (1.0, 0.0, 0.0)
    range: float | None = None
    shadows: bool = False
    shadow_map: int | None = None
    shadow_filter: str | None = None

    def __post_init__(self):
        _shadow_fields(self)
        object.__setattr__(self, "position", tuple(_homogeneous("position", self.position).tolist()))
        for name in ("ambient", "diffuse", "specular"):
            object.__setattr__(self, name, tuple(v.rgba(name, getattr(self, name)).tolist()))
        object.__setattr__(self, "attenuation", _attenuation(self.attenuation))
        object.__setattr__(self, "range", _range(self.range, self.position[3] == 0.0))

    @property
    def directional(self) -> bool:
        return self.position[3] == 0.0

    @property
    def kind(self) -> str:
        """'directional' (w = 0) or 'point': one of clshade.abi.LIGHT_KINDS."""
        return "directional" if self.directional else "point"


@dataclass(frozen=True)
class SpotLight:
    """A spotlight: a point light whose light is limited to a cone.

    position: 3 or 4 numbers (w must not be 0).  direction: the cone's axis
    (non-zero, normalised here).  cutoff: half-angle in degrees, in [0, 90], or
    180 for no cone (a plain point light).  exponent: alpha >= 0 of the
    cos(phi)^alpha falloff inside the cone.  range, shadows, shadow_map,
    shadow_filter: as for PointLight (a spot's map is a perspective one over
    its cone, or a cube map for a cone wider than clshade.shadows.MAX_SPOT_MAP_HALF_ANGLE)."""
    position: tuple
    direction: tuple
    cutoff: float
    exponent: float = 0.0
    ambient: tuple = (0.2, 0.2, 0.2, 1.0)
    diffuse: tuple = (1.0, 1.0, 1.0, 1.0)
    specular: tuple = (1.0, 1.0, 1.0, 1.0)
    attenuation: tuple = (1.0, 0.0, 0.0)
    range: float | None = None
    shadows: bool = False
    shadow_map: int | None = None
    shadow_filter: str | None = None

    def __post_init__(self):
        _shadow_fields(self)
        object.__setattr__(self, "range", _range(self.range, False))
        pos = _homogeneous("position", self.position)
        if pos[3] == 0:
            raise ValidationError("position: a SpotLight needs a finite position (w != 0); use PointLight for w = 0")
        object.__setattr__(self, "position", tuple(pos.tolist()))
        d = v.vector("direction", self.direction, 3)
        if not np.any(d != 0):
            raise ValidationError("direction: expected a non-zero spot direction, got a zero-length vector")
        # its unit vector, for every finite non-zero length (1e308 and 1e-308 alike)
        object.__setattr__(self, "direction", tuple(_normals.unit_rows(d[None])[0].tolist()))
        c = v.scalar("cutoff", self.cutoff)
        if not (0.0 <= c <= 90.0 or c == 180.0):
            raise ValidationError(f"cutoff: expected degrees in [0, 90] or exactly 180 (no cone), got {c:g}")
        object.__setattr__(self, "cutoff", c)
        object.__setattr__(self, "exponent", _exponent("exponent", self.exponent))
        for name in ("ambient", "diffuse", "specular"):
            object.__setattr__(self, name, tuple(v.rgba(name, getattr(self, name)).tolist()))
        object.__setattr__(self, "attenuation", _attenuation(self.attenuation))

    @property
    def directional(self) -> bool:
        return False

    @property
    def kind(self) -> str:
        """'spot', or 'point' for cutoff 180 (no cone): one of clshade.abi.LIGHT_KINDS."""
        return "point" if self.cutoff == 180.0 else "spot"

    @property
    def cos_cutoff(self) -> float:
        """cos(cutoff), exact at 0 and 90 degrees; -2 (everything inside) for 180."""
        if self.cutoff == 180.0:
            return -2.0
        if self.cutoff == 90.0:
            return 0.0
        return float(np.cos(np.radians(self.cutoff)))


@dataclass(frozen=True)
class Camera:
    """A camera: view matrix plus a perspective or orthographic projection.

    Build it with :meth:`look_at` (perspective) or :meth:`orthographic`."""
    eye: tuple
    at: tuple
    up: tuple
    projection: str = "perspective"
    fov_y: float = 45.0
    height: float = 2.0
    near: float = 0.1
    far: float = 100.0

    def __post_init__(self):
        eye = v.bounded_coordinates("eye", v.vector("eye", self.eye, 3))
        at = v.bounded_coordinates("at", v.vector("at", self.at, 3))
        up = v.vector("up", self.up, 3)
        f = at - eye
        if not np.max(np.abs(f)) > 0:
            raise ValidationError("eye, at: the camera needs eye != at (no view direction)")
        # unit vectors scaled first: the up vector may be of any magnitude
        sin_angle = np.linalg.norm(np.cross(v.unit_vector("eye, at", f, "view direction"),
                                            v.unit_vector("up", up, "up vector")))
        if sin_angle < 1e-6:
            raise ValidationError("up: must not be parallel to the view direction (at - eye)")
        v.choice("projection", self.projection, ("perspective", "orthographic"))
        near = v.scalar("near", self.near, minimum=0.0, exclusive_minimum=True)
        far = v.scalar("far", self.far)
        if not far > near:
            raise ValidationError(f"far: expected far > near = {near:g}, got {far:g}")
        fov = v.scalar("fov_y", self.fov_y, minimum=0.0, exclusive_minimum=True)
        if not fov < 180:
            raise ValidationError(f"fov_y: expected degrees in (0, 180), got {fov:g}")
        h = v.scalar("height", self.height, minimum=0.0, exclusive_minimum=True)
        for name, value in (("eye", eye), ("at", at), ("up", up)):
            object.__setattr__(self, name, tuple(value.tolist()))
        for name, value in (("near", near), ("far", far), ("fov_y", fov), ("height", h)):
            object.__setattr__(self, name, value)

    @classmethod
    def look_at(cls, eye, at, up, fov_y=45.0, near=0.1, far=100.0) -> "Camera":
        """Perspective camera at eye looking at at; fov_y is the vertical field of view in degrees."""
        return cls(eye, at, up, "perspective", fov_y=fov_y, near=near, far=far)

    @classmethod
    def orthographic(cls, eye, at, up, height=2.0, near=0.1, far=100.0) -> "Camera":
        """Orthographic camera; height is the world-space height of the view volume."""
        return cls(eye, at, up, "orthographic", height=height, near=near, far=far)

    @classmethod
    def fit(cls, scene_or_objects, direction=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov_y=45.0, margin=1.1,
            aspect=1.0, projection="perspective") -> "Camera":
        """A camera looking along direction that frames the bounding sphere of
        scene_or_objects (a Scene or Objects) whole, its radius times margin
        fitting the view of a width/height = aspect image (clshade.framing)."""
        from .framing import fit
        return fit(scene_or_objects, direction=direction, up=up, fov_y=fov_y, margin=margin, aspect=aspect,
                   projection=projection)

    @property
    def view(self) -> np.ndarray:
        """(4, 4) float64 world-to-eye matrix (a new array each time: the caller may change it)."""
        # made once per camera (a frame asks for it several times); a camera never changes
        cached = self.__dict__.get("_view")
        if cached is None:
            cached = transforms.look_at(np.array(self.eye), np.array(self.at), np.array(self.up))
            object.__setattr__(self, "_view", cached)
        return cached.copy()

    def projection_matrix(self, aspect: float) -> np.ndarray:
        """(4, 4) float64 eye-to-clip matrix for an image of the given width/height."""
        if self.projection == "perspective":
            return transforms.perspective(self.fov_y, aspect, self.near, self.far)
        return transforms.orthographic(self.height / 2.0, aspect, self.near, self.far)


class Object:
    """A mesh placed in the world with a material.

    model: (4, 4) affine model matrix (last row 0 0 0 1) with an invertible
    3x3 part; None means identity."""

    def __init__(self, mesh: Mesh, material: Material | None = None, model=None):
        if not isinstance(mesh, Mesh):
            raise ValidationError(f"mesh: expected a clshade.Mesh, got {type(mesh).__name__}")
        if material is None:
            material = Material()
        if not isinstance(material, Material):
            raise ValidationError(f"material: expected a clshade.Material, got {type(material).__name__}")
        m = np.eye(4) if model is None else v.finite_array("model", model, (4, 4))
        if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
            raise ValidationError(f"model: expected an affine matrix with last row (0, 0, 0, 1), got {m[3].tolist()}")
        a = m[:3, :3]
        scale = np.max(np.abs(a))
        if not scale > 0 or abs(np.linalg.det(a / scale)) < 1e-12:
            raise ValidationError("model: the 3x3 part must be invertible (a zero scale flattens the mesh)")
        self.mesh, self.material, self.model = mesh, material, m

    def __repr__(self) -> str:
        return f"Object({self.mesh!r}, {self.material!r})"


def check_lights(lights) -> tuple:
    """A light or a sequence of them, as a tuple of PointLight / SpotLight."""
    if isinstance(lights, (PointLight, SpotLight)):
        lights = (lights,)
    else:
        try:
            lights = tuple(lights)
        except TypeError:
            raise ValidationError(f"lights: expected a PointLight, a SpotLight or a sequence of them (may be "
                                  f"empty), got {type(lights).__name__}") from None
    for i, light in enumerate(lights):
        if not isinstance(light, (PointLight, SpotLight)):
            raise ValidationError(f"lights[{i}]: expected a PointLight or SpotLight, got {type(light).__name__}")
    return lights


@dataclass(frozen=True)
class Scene:
    """Objects, lights and a camera; background is the RGBA of empty pixels."""
    objects: tuple
    lights: tuple
    camera: Camera
    background: tuple = field(default=(0.0, 0.0, 0.0, 1.0))

    def __post_init__(self):
        if isinstance(self.objects, Object):
            objs = (self.objects,)
        else:
            try:
                objs = tuple(self.objects)
            except TypeError:
                raise ValidationError(f"objects: expected a clshade.Object or a sequence of them, got "
                                      f"{type(self.objects).__name__}") from None
        if not objs:
            raise ValidationError("objects: expected at least one clshade.Object")
        for i, o in enumerate(objs):
            if not isinstance(o, Object):
                raise ValidationError(f"objects[{i}]: expected a clshade.Object, got {type(o).__name__}")
        lights = check_lights(self.lights)
        if not isinstance(self.camera, Camera):
            raise ValidationError(f"camera: expected a clshade.Camera, got {type(self.camera).__name__}")
        object.__setattr__(self, "objects", objs)
        object.__setattr__(self, "lights", lights)
        object.__setattr__(self, "background", tuple(v.rgba("background", self.background).tolist()))


def _from_pyvista(cls, polydata, *, keep_normals: bool = False, crease_angle=None) -> "Mesh":
    """Mesh of a pyvista/VTK dataset (see :func:`clshade.meshio.from_pyvista`);
    crease_angle: None, or degrees for :meth:`Mesh.with_creases`."""
    from . import meshio
    return meshio.from_pyvista(cls, polydata, keep_normals=keep_normals, crease_angle=crease_angle)


def _to_pyvista(self, *, normals: bool = True):
    """This mesh as a pyvista.PolyData (see :func:`clshade.meshio.to_pyvista`)."""
    from . import meshio
    return meshio.to_pyvista(self, normals=normals)


def _read(cls, path, *, keep_normals: bool = False) -> "Mesh":
    """Read a mesh file via pyvista (see :func:`clshade.meshio.read`)."""
    from . import meshio
    return meshio.read(cls, path, keep_normals=keep_normals)


Mesh.from_pyvista = classmethod(_from_pyvista)
Mesh.to_pyvista = _to_pyvista
Mesh.read = classmethod(_read)
