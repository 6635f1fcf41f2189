"""Scene files: a whole scene, its image size and render settings in TOML.

Read with the standard library's ``tomllib``; written by a small emitter
here (no extra dependency).  Every error is a :class:`ValidationError` whose
message starts with the key it is about (``objects[1].material.diffuse:``)
and says what was expected.  Example::

    [image]
    width = 800                 # pixels
    height = 600
    background = [0.05, 0.06, 0.08]

    [render]                    # defaults for `clshade render`; the CLI can override them
    shading = "phong"           # flat | gouraud | phong | toon
    specular = "blinn"          # blinn | phong
    precision = "float"         # float | fast | double
    toon = true                 # true: the lecture's bands, or a list of band lower edges
    samples = 1                 # antialiasing: 1, 4, 9 or 16 samples per pixel (clshade.antialias)

    [camera]
    eye = [0, 3, 6.5]
    at = [0, 0.6, 0]
    up = [0, 1, 0]              # default [0, 1, 0]
    projection = "perspective"  # or "orthographic" (then `height` is the view height)
    fov_y = 45                  # degrees, vertical
    near = 0.1
    far = 100
    # or: fit = true, with optional direction = [0, 0, -1], up, fov_y, margin = 1.1
    # (Camera.fit: frames the objects' bounding sphere; no eye, at, near, far)

    [materials.gold]            # named materials; objects may also give an inline table
    ambient = [0.25, 0.2, 0.07]
    diffuse = [0.75, 0.6, 0.23]
    specular = [0.63, 0.56, 0.37]
    shininess = 51.2

    [[objects]]
    mesh = "torus"              # a built-in name (clshade.shapes.BUILTIN) or a file path,
    args = { ring_radius = 0.75 }   # relative to the scene file; args: the built-in's arguments
    material = "gold"
    translate = [0, 0.9, 0]     # model = translate @ rotate @ scale; or give `model`, a 4x4 matrix
    rotate = [-60, 1, 0, 0]     # angle in degrees and axis; or a list of these, applied in order
    scale = 1.0                 # a number or [sx, sy, sz]

    [[lights]]
    type = "point"              # point | directional | spot
    position = [3, 5, 4]
    attenuation = [1, 0.02, 0.005]

    [[lights]]
    type = "directional"
    direction = [0, -1, -1]     # the way the light travels (towards the scene)

    [[lights]]
    type = "spot"
    position = [-1, 4, 2.5]
    direction = [0.1, -1, -0.6] # the cone's axis, away from the light
    cutoff = 28                 # degrees, in [0, 90] (or 180: no cone)
    exponent = 8

Colours are RGB or RGBA lists (alpha 1 when left out); each light also takes
ambient, diffuse and specular colours, and point and spot lights attenuation
[kc, kl, kq] and, where the library has it, range (the distance beyond which
the light contributes nothing).  Every light takes shadows = true (it casts
shadows), shadow_map = 2048 (texels per side, a power of two) and
shadow_filter = "none" | "pcf3" | "pcf5" (clshade.shadows).  Lights are in
world space.
"""
from __future__ import annotations

import inspect
import json
import math
import numbers
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import atomicio, transforms
from . import validate as v
from .errors import ValidationError
from .scene import Camera, Material, Mesh, Object, PointLight, Scene, SpotLight
from .settings import PRECISIONS, SHADINGS, SPECULAR_MODELS

LIGHT_TYPES = ("point", "directional", "spot")

_TOP_KEYS = ("image", "render", "camera", "materials", "objects", "lights")
_IMAGE_KEYS = ("width", "height", "background")
_RENDER_KEYS = ("shading", "specular", "precision", "toon", "outline", "samples")
_CAMERA_KEYS = ("eye", "at", "up", "projection", "fov_y", "height", "near", "far", "fit", "direction", "margin")
_MATERIAL_KEYS = ("ambient", "diffuse", "specular", "shininess")
_OBJECT_KEYS = ("mesh", "args", "keep_normals", "crease_angle", "material", "model", "translate", "rotate", "scale")
_COLOUR_KEYS = ("ambient", "diffuse", "specular")
_SHADOW_KEYS = ("shadows", "shadow_map", "shadow_filter")
_LIGHT_KEYS = {
    "point": ("type", "position", *_COLOUR_KEYS, "attenuation", "range", *_SHADOW_KEYS),
    "directional": ("type", "direction", *_COLOUR_KEYS, *_SHADOW_KEYS),
    "spot": ("type", "position", "direction", "cutoff", "exponent", *_COLOUR_KEYS, "attenuation", "range",
             *_SHADOW_KEYS),
}


@dataclass(frozen=True)
class MeshRef:
    """Where an object's mesh came from: a built-in name (with its args) or a file.

    name: the built-in name, or None; path: absolute Path of the file, or
    None; args: keyword arguments of the built-in; keep_normals: for files;
    crease_angle: None, or degrees for Mesh.with_creases, applied to the
    mesh as loaded."""
    name: str | None = None
    path: Path | None = None
    args: dict = field(default_factory=dict)
    keep_normals: bool = False
    crease_angle: float | None = None


@dataclass(frozen=True)
class SceneFile:
    """A scene with the image size and render settings a scene file holds.

    scene: the clshade.Scene; width, height: image size in pixels; shading,
    specular, precision, toon: the arguments for Renderer.render; meshes: one
    MeshRef per object (None for a mesh made in code, which :func:`save`
    writes to a VTP file beside the scene file); path: the file it was read
    from, if any; material_names: (name, Material) pairs of the file's
    [materials], so that writing it back keeps the names; outline: None,
    True or a table for Renderer.render's outline (clshade.outline)."""
    scene: Scene
    width: int = 800
    height: int = 600
    shading: str = "phong"
    specular: str = "blinn"
    precision: str = "float"
    toon: object = True
    meshes: tuple = ()
    path: Path | None = None
    material_names: tuple = ()
    outline: object = None
    samples: int = 1

    def __post_init__(self):
        if not isinstance(self.scene, Scene):
            raise ValidationError(f"scene: expected a clshade.Scene, got {type(self.scene).__name__}")
        width, height = v.image_size(self.width, self.height)
        object.__setattr__(self, "width", width)
        object.__setattr__(self, "height", height)
        v.choice("shading", self.shading, SHADINGS)
        v.choice("specular", self.specular, SPECULAR_MODELS)
        v.choice("precision", self.precision, PRECISIONS)
        from .packing import toon_bands
        if self.toon is None or isinstance(self.toon, (bool, np.bool_)):
            if not self.toon:
                raise ValidationError(f"toon: expected True (the lecture's bands) or a sequence of band "
                                      f"edges, got {self.toon!r}")
        else:        # band edges: checked now, not when save or render meets them
            toon_bands(self.toon)
            object.__setattr__(self, "toon", tuple(float(x) for x in np.asarray(self.toon, dtype=float)))
        meshes = tuple(self.meshes) or (None,) * len(self.scene.objects)
        if len(meshes) != len(self.scene.objects):
            raise ValidationError(f"meshes: expected one MeshRef (or None) per object, "
                                  f"{len(self.scene.objects)}, got {len(meshes)}")
        object.__setattr__(self, "meshes", meshes)
        from .antialias import grid_factor
        grid_factor(self.samples)

    def render_kwargs(self) -> dict:
        """Keyword arguments for Renderer.render(scene, width, height, **kwargs)."""
        kwargs = dict(shading=self.shading, specular=self.specular, precision=self.precision, toon=self.toon,
                      samples=self.samples)
        if self.outline is not None:        # only when set: callers without outlines see what they always did
            kwargs["outline"] = self.outline
        return kwargs

    def render(self, renderer=None, **overrides):
        """Render with the file's settings (overrides replace them); returns a clshade.Frame."""
        from .render import Renderer
        renderer = renderer or Renderer()
        kwargs = dict(self.render_kwargs(), **overrides)
        width = kwargs.pop("width", self.width)
        height = kwargs.pop("height", self.height)
        return renderer.render(self.scene, width, height, **kwargs)


# -- reading ---------------------------------------------------------------------

def _tomllib():
    """The standard library's TOML reader (Python 3.11+), or tomli, its backport."""
    try:
        import tomllib
    except ModuleNotFoundError:   # Python 3.10
        try:
            import tomli as tomllib
        except ModuleNotFoundError:
            raise ImportError("reading scene files needs Python 3.11 (tomllib) or, on 3.10, "
                              "`pip install tomli`") from None
    return tomllib


def _fail(where: str, message: str):
    raise ValidationError(f"{where}: {message}")


def _describe(value) -> str:
    kind = {dict: "a table", list: "an array", str: "a string", bool: "a boolean",
            int: "an integer", float: "a float"}.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{kind} {text if len(text) <= 40 else text[:37] + '...'}"


def _table(where: str, value, allowed: tuple) -> dict:
    if not isinstance(value, dict):
        _fail(where, f"expected a table, got {_describe(value)}")
    unknown = [k for k in value if k not in allowed]
    if unknown:
        _fail(f"{where}.{unknown[0]}" if where else unknown[0],
              f"unknown key; expected one of {', '.join(allowed)}")
    return value


def _key(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _wrap(where: str, build, *args, **kwargs):
    """Call a clshade constructor; its errors ('name: ...') get the key path in front."""
    try:
        return build(*args, **kwargs)
    except ValidationError as exc:
        raise ValidationError(f"{where}.{exc}" if where else str(exc)) from None


def _number(where: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        _fail(where, f"expected a number, got {_describe(value)}")
    return float(value)


def _numbers(where: str, value, lengths: tuple) -> list:
    if not isinstance(value, list) or len(value) not in lengths:
        _fail(where, f"expected an array of {' or '.join(map(str, lengths))} numbers, got {_describe(value)}")
    return [_number(f"{where}[{i}]", x) for i, x in enumerate(value)]


def _string(where: str, value, options: tuple | None = None) -> str:
    if not isinstance(value, str):
        want = f"one of {', '.join(map(repr, options))}" if options else "a string"
        _fail(where, f"expected {want}, got {_describe(value)}")
    if options is not None and value not in options:
        _fail(where, f"expected one of {', '.join(map(repr, options))}, got {value!r}")
    return value


def _required(where: str, table: dict, key: str, what: str):
    if key not in table:
        _fail(_key(where, key), f"missing; expected {what}")
    return table[key]


def _image(doc: dict) -> tuple:
    t = _table("image", doc.get("image", {}), _IMAGE_KEYS)
    width, height = t.get("width", 800), t.get("height", 600)
    width, height = _wrap("image", v.image_size, width, height)
    background = _numbers("image.background", t["background"], (3, 4)) if "background" in t else (0, 0, 0, 1)
    return width, height, tuple(_wrap("image", v.rgba, "background", background).tolist())


def _render(doc: dict) -> dict:
    t = _table("render", doc.get("render", {}), _RENDER_KEYS)
    out = {"shading": _string("render.shading", t.get("shading", "phong"), SHADINGS),
           "specular": _string("render.specular", t.get("specular", "blinn"), SPECULAR_MODELS),
           "precision": _string("render.precision", t.get("precision", "float"), PRECISIONS)}
    toon = t.get("toon", True)
    if isinstance(toon, bool):
        if not toon:
            _fail("render.toon", "expected true or an array of band edges in [0, 1], got false")
    elif isinstance(toon, list):
        toon = tuple(_numbers("render.toon", toon, tuple(range(1, 33))))
        from .packing import toon_bands
        _wrap("render", toon_bands, toon)
    else:
        _fail("render.toon", f"expected true or an array of band edges in [0, 1], got {_describe(toon)}")
    out["toon"] = toon
    if "outline" in t:
        from .outline import check_outline
        outline = t["outline"]
        if not isinstance(outline, (bool, dict)):
            _fail("render.outline", f"expected true, false or a table of outline keys, got {_describe(outline)}")
        _wrap("render", check_outline, outline)
        out["outline"] = None if outline is False else outline
    if "samples" in t:
        from .antialias import grid_factor
        _wrap("render", grid_factor, t["samples"])
        out["samples"] = int(t["samples"])
    return out


def _camera_fit(t: dict) -> dict:
    """Camera.fit's keyword arguments of a [camera] table with fit = true: the
    view direction is direction, or at - eye where both are given."""
    kwargs = {"projection": _string("camera.projection", t.get("projection", "perspective"),
                                    ("perspective", "orthographic"))}
    for key in ("eye", "at", "near", "far", "height"):
        if key in t:
            _fail(f"camera.{key}", "not with fit = true (the fitted camera decides it); give direction instead")
    if "direction" in t:
        kwargs["direction"] = _numbers("camera.direction", t["direction"], (3,))
    for key in ("up",):
        if key in t:
            kwargs[key] = _numbers(f"camera.{key}", t[key], (3,))
    for key in ("fov_y", "margin"):
        if key in t:
            kwargs[key] = _number(f"camera.{key}", t[key])
    return kwargs


def _camera(doc: dict) -> Camera | dict:
    """The [camera] table's Camera, or with fit = true Camera.fit's arguments
    (the objects it frames are read later)."""
    if "camera" not in doc:
        _fail("camera", "missing table; expected [camera] with at least eye and at")
    t = _table("camera", doc["camera"], _CAMERA_KEYS)
    fit = t.get("fit", False)
    if not isinstance(fit, bool):
        _fail("camera.fit", f"expected true or false, got {_describe(fit)}")
    if fit:
        return _camera_fit(t)
    for key in ("direction", "margin"):
        if key in t:
            _fail(f"camera.{key}", "only with fit = true")
    kwargs = {}
    for key in ("eye", "at", "up"):
        if key == "up" and key not in t:
            kwargs[key] = (0.0, 1.0, 0.0)
            continue
        kwargs[key] = _numbers(f"camera.{key}", _required("camera", t, key, "an array of 3 numbers"), (3,))
    kwargs["projection"] = _string("camera.projection", t.get("projection", "perspective"),
                                   ("perspective", "orthographic"))
    for key in ("fov_y", "height", "near", "far"):
        if key in t:
            kwargs[key] = _number(f"camera.{key}", t[key])
    return _wrap("camera", Camera, **kwargs)


def _material(where: str, t) -> Material:
    t = _table(where, t, _MATERIAL_KEYS)
    kwargs = {k: _numbers(f"{where}.{k}", t[k], (3, 4)) for k in _COLOUR_KEYS if k in t}
    if "shininess" in t:
        kwargs["shininess"] = _number(f"{where}.shininess", t["shininess"])
    return _wrap(where, Material, **kwargs)


def _materials(doc: dict) -> dict:
    t = doc.get("materials", {})
    if not isinstance(t, dict):
        _fail("materials", f"expected a table of named materials ([materials.NAME]), got {_describe(t)}")
    return {name: _material(f"materials.{name}", value) for name, value in t.items()}


def _builtin_args(where: str, name: str, args) -> dict:
    from .shapes import BUILTIN
    if not isinstance(args, dict):
        _fail(where, f"expected a table of {name}'s arguments, got {_describe(args)}")
    params = inspect.signature(BUILTIN[name]).parameters
    for key, value in args.items():
        if key not in params:
            listing = ", ".join(params) if params else "none"
            _fail(f"{where}.{key}", f"unknown argument of {name!r}; expected one of: {listing}")
        default = params[key].default
        if isinstance(default, int) and not isinstance(default, bool):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                _fail(f"{where}.{key}", f"expected a positive integer, got {_describe(value)}")
        else:
            value = _number(f"{where}.{key}", value)
            if not value > 0 or not math.isfinite(value):
                _fail(f"{where}.{key}", f"expected a positive number, got {value:g}")
    return dict(args)


def _mesh_ref(where: str, t: dict, base_dir: Path) -> MeshRef:
    from .shapes import BUILTIN
    spec = _required(where, t, "mesh", f"a built-in name ({', '.join(BUILTIN)}) or a mesh file path")
    spec = _string(f"{where}.mesh", spec)
    keep = t.get("keep_normals", False)
    if not isinstance(keep, bool):
        _fail(f"{where}.keep_normals", f"expected true or false, got {_describe(keep)}")
    crease = None
    if "crease_angle" in t:
        crease = _number(f"{where}.crease_angle", t["crease_angle"])
        if not 0 <= crease <= 180:
            _fail(f"{where}.crease_angle", f"expected degrees in [0, 180], got {crease:g}")
        if keep:
            _fail(f"{where}.crease_angle", "computes its own vertex normals; it cannot be combined with "
                                           "keep_normals = true")
    if spec in BUILTIN:
        if keep:
            _fail(f"{where}.keep_normals", f"applies to mesh files only, not the built-in {spec!r}")
        return MeshRef(name=spec, args=_builtin_args(f"{where}.args", spec, t.get("args", {})),
                       crease_angle=crease)
    path = Path(spec).expanduser()
    if not path.is_absolute():
        path = base_dir / path
    if not path.exists() and not path.is_symlink():
        _fail(f"{where}.mesh", f"expected a built-in name ({', '.join(BUILTIN)}) or a mesh file path, "
                               f"got {spec!r} (no such file: {str(path)!r})")
    try:
        _check_file(f"{where}.mesh", path, "mesh file")
    except FileNotFoundError as exc:
        raise ValidationError(str(exc)) from None
    if "args" in t:
        _fail(f"{where}.args", f"applies to built-in meshes only, not to the file {spec!r}")
    return MeshRef(path=path.resolve(), keep_normals=keep, crease_angle=crease)


def load_mesh(ref: MeshRef, where: str = "mesh") -> Mesh:
    """The Mesh a MeshRef names (a built-in called with its args, or the file
    read), split at its crease angle if it has one."""
    from .shapes import BUILTIN
    if ref.name is not None:
        try:
            mesh = BUILTIN[ref.name](**ref.args)
        except ValidationError as exc:
            raise ValidationError(f"{where.rsplit('.', 1)[0]}.args.{exc}") from None
    else:
        try:
            mesh = Mesh.read(ref.path, keep_normals=ref.keep_normals)
        except (ValidationError, OSError) as exc:
            raise ValidationError(f"{where}: {exc}") from None
    return mesh if ref.crease_angle is None else mesh.with_creases(ref.crease_angle)


def _rotations(where: str, value) -> np.ndarray:
    if isinstance(value, list) and value and all(isinstance(r, list) for r in value):
        items = [(f"{where}[{i}]", r) for i, r in enumerate(value)]
    else:
        items = [(where, value)]
    m = np.eye(4)
    for key, r in items:
        angle, *axis = _numbers(key, r, (4,))
        if not (np.all(np.isfinite(axis)) and np.max(np.abs(axis)) > 0):
            _fail(key, f"expected [angle, x, y, z] with a finite non-zero axis, got {axis}")
        m = transforms.rotation(angle, axis) @ m          # later rotations apply after earlier ones
    return m


def _model(where: str, t: dict) -> np.ndarray | None:
    placed = [k for k in ("translate", "rotate", "scale") if k in t]
    if "model" in t:
        if placed:
            _fail(f"{where}.model", f"give either model or {'/'.join(placed)}, not both")
        rows = t["model"]
        if not isinstance(rows, list) or len(rows) != 4:
            _fail(f"{where}.model", f"expected a 4x4 matrix (4 arrays of 4 numbers), got {_describe(rows)}")
        return np.array([_numbers(f"{where}.model[{i}]", r, (4,)) for i, r in enumerate(rows)])
    if not placed:
        return None
    m = np.eye(4)
    if "scale" in t:
        s = t["scale"]
        factors = _numbers(f"{where}.scale", s, (3,)) if isinstance(s, list) else _number(f"{where}.scale", s)
        m = transforms.scaling(factors)
    if "rotate" in t:
        m = _rotations(f"{where}.rotate", t["rotate"]) @ m
    if "translate" in t:
        m = transforms.translation(_numbers(f"{where}.translate", t["translate"], (3,))) @ m
    return m


def _objects(doc: dict, materials: dict, base_dir: Path) -> tuple:
    items = _required("", doc, "objects", "an array of tables ([[objects]]) with at least one object")
    if not isinstance(items, list) or not items:
        _fail("objects", f"expected an array of tables ([[objects]]) with at least one object, got {_describe(items)}")
    objects, refs, cache = [], [], {}
    for i, t in enumerate(items):
        where = f"objects[{i}]"
        t = _table(where, t, _OBJECT_KEYS)
        ref = _mesh_ref(where, t, base_dir)
        key = (ref.name, str(ref.path), json.dumps(ref.args, sort_keys=True), ref.keep_normals, ref.crease_angle)
        if key not in cache:
            cache[key] = load_mesh(ref, f"{where}.mesh")
        material = t.get("material")
        if material is None:
            material = Material()
        elif isinstance(material, str):
            if material not in materials:
                defined = ", ".join(materials) or "none"
                _fail(f"{where}.material", f"no material named {material!r} in [materials] (defined: {defined})")
            material = materials[material]
        else:
            material = _material(f"{where}.material", material)
        model = _model(where, t)
        objects.append(_wrap(where, Object, cache[key], material, model))
        refs.append(ref)
    return tuple(objects), tuple(refs)


def _shadow_settings(where: str, t: dict) -> dict:
    """A light table's shadows = true|false, shadow_map = <power of two>,
    shadow_filter = "none"|"pcf3"|"pcf5" (clshade.shadows), checked here so
    that errors name the key."""
    from . import shadows
    out = {}
    if "shadows" in t:
        out["shadows"] = shadows.check_switch(f"{where}.shadows", t["shadows"])
    if "shadow_map" in t:
        out["shadow_map"] = shadows.check_map_size(f"{where}.shadow_map", t["shadow_map"])
    if "shadow_filter" in t:
        out["shadow_filter"] = shadows.check_filter(f"{where}.shadow_filter", t["shadow_filter"])
    return out


def _light(where: str, t) -> PointLight | SpotLight:
    if not isinstance(t, dict):
        _fail(where, f"expected a table, got {_describe(t)}")
    kind = _string(f"{where}.type", _required(where, t, "type", f"one of {', '.join(map(repr, LIGHT_TYPES))}"),
                   LIGHT_TYPES)
    _table(where, t, _LIGHT_KEYS[kind])
    kwargs = {k: _numbers(f"{where}.{k}", t[k], (3, 4)) for k in _COLOUR_KEYS if k in t}
    if "attenuation" in t:
        kwargs["attenuation"] = _numbers(f"{where}.attenuation", t["attenuation"], (3,))
    if "range" in t:
        kwargs["range"] = _number(f"{where}.range", t["range"])
    kwargs.update(_shadow_settings(where, t))
    if kind == "directional":
        d = _numbers(f"{where}.direction", _required(where, t, "direction", "an array of 3 numbers"), (3,))
        if not (np.all(np.isfinite(d)) and np.max(np.abs(d)) > 0):
            _fail(f"{where}.direction", f"expected a finite non-zero direction, got {d}")
        return _wrap(where, PointLight, (-d[0], -d[1], -d[2], 0.0), **kwargs)
    kwargs["position"] = _numbers(f"{where}.position",
                                  _required(where, t, "position", "an array of 3 (or homogeneous 4) numbers"), (3, 4))
    if kind == "point":
        return _wrap(where, PointLight, **kwargs)
    kwargs["direction"] = _numbers(f"{where}.direction",
                                   _required(where, t, "direction", "an array of 3 numbers (the cone's axis)"), (3,))
    kwargs["cutoff"] = _number(f"{where}.cutoff",
                               _required(where, t, "cutoff", "the cone's half-angle in degrees, in [0, 90]"))
    if "exponent" in t:
        kwargs["exponent"] = _number(f"{where}.exponent", t["exponent"])
    return _wrap(where, SpotLight, **kwargs)


def _lights(doc: dict) -> tuple:
    items = doc.get("lights", [])
    if not isinstance(items, list):
        _fail("lights", f"expected an array of tables ([[lights]]), got {_describe(items)}")
    return tuple(_light(f"lights[{i}]", t) for i, t in enumerate(items))


def from_dict(doc: dict, base_dir=".", path=None) -> SceneFile:
    """A SceneFile from an already parsed TOML document (a dict); mesh paths are relative to base_dir."""
    _table("", doc, _TOP_KEYS)
    base_dir = Path(base_dir)
    width, height, background = _image(doc)
    render = _render(doc)
    camera = _camera(doc)
    materials = _materials(doc)
    objects, refs = _objects(doc, materials, base_dir)
    lights = _lights(doc)
    if isinstance(camera, dict):           # [camera] fit = true: frame the objects' bounding sphere
        camera = _wrap("camera", Camera.fit, objects, aspect=width / height, **camera)
    scene = Scene(objects, lights, camera, background)
    return SceneFile(scene, width, height, meshes=refs, path=path,
                     material_names=tuple((name, m) for name, m in materials.items()), **render)


def loads(text: str, base_dir=".") -> SceneFile:
    """Parse a scene from TOML text; mesh paths are relative to base_dir."""
    if not isinstance(text, str):
        raise ValidationError(f"text: expected TOML text (str), got {type(text).__name__}")
    toml = _tomllib()
    try:
        doc = toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise ValidationError(f"scene file: invalid TOML: {exc}") from None
    except RecursionError:      # tomllib parses nested arrays and inline tables recursively
        raise ValidationError("scene file: invalid TOML: arrays or tables nested too deeply") from None
    return from_dict(doc, base_dir)


#: Largest scene file read (a scene file holds settings, not data).
MAX_SCENE_BYTES = 16 * 2 ** 20


def _check_file(where: str, p: Path, what: str) -> None:
    """Raise unless p is a regular file (through links): FileNotFoundError for
    nothing there, ValidationError for a directory, a device or pipe (such as
    /dev/zero, which would be read for ever) or a dangling link or loop."""
    if p.is_symlink() and not p.exists():
        raise ValidationError(f"{where}: {str(p)!r} is a symbolic link to nothing (dangling, or a loop)")
    if not p.exists():
        raise FileNotFoundError(f"{where}: no such {what}: {str(p)!r}")
    if p.is_dir():
        raise ValidationError(f"{where}: expected a {what}, got a directory: {str(p)!r}")
    if not p.is_file():
        raise ValidationError(f"{where}: expected a {what}, got {str(p)!r}, which is not a regular file "
                              "(a device, pipe or socket)")


def load(path) -> SceneFile:
    """Read a scene file (TOML); mesh paths in it are relative to its folder."""
    if not isinstance(path, (str, os.PathLike)):
        raise ValidationError(f"path: expected a file path, got {type(path).__name__}")
    p = Path(path)
    _check_file("path", p, "scene file")
    toml = _tomllib()
    try:
        if p.stat().st_size > MAX_SCENE_BYTES:
            raise ValidationError(f"path: {p.name} holds {p.stat().st_size} bytes; a scene file may hold "
                                  f"{MAX_SCENE_BYTES} (meshes go in mesh files)")
        doc = toml.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ValidationError(f"path: {p.name} is not UTF-8 text ({exc.reason})") from None
    except toml.TOMLDecodeError as exc:
        raise ValidationError(f"{p.name}: invalid TOML: {exc}") from None
    except RecursionError:
        raise ValidationError(f"{p.name}: invalid TOML: arrays or tables nested too deeply") from None
    sf = from_dict(doc, p.parent, p.resolve())
    return sf


# -- writing ---------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_string(text: str) -> str:
    """text as a TOML basic string.  JSON's escapes are TOML's, but JSON leaves
    U+007F (DEL) bare, which TOML forbids: it is escaped too.  Text that
    UTF-8 cannot hold (a lone surrogate) is refused."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ValidationError(f"value: {text!r} holds a lone surrogate, which a UTF-8 scene file cannot hold") from None
    return json.dumps(text, ensure_ascii=False).replace("\x7f", "\\u007f")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else _toml_string(key)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        x = float(value)
        if not math.isfinite(x):
            raise ValidationError(f"value: TOML scene files hold finite numbers only, got {x}")
        return repr(x)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, Path):
        return _toml_string(value.as_posix())
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in value.items()) + " }"
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise ValidationError(f"value: cannot write {type(value).__name__} to TOML")


def _toml_table(lines: list, header: str, table: dict) -> None:
    lines.append("")
    lines.append(header)
    lines.extend(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in table.items())


def _light_table(light) -> dict:
    if isinstance(light, SpotLight):
        t = {"type": "spot", "position": list(light.position[:3]), "direction": list(light.direction),
             "cutoff": light.cutoff, "exponent": light.exponent}
    elif light.directional:
        t = {"type": "directional", "direction": [-x for x in light.position[:3]]}
    else:
        t = {"type": "point", "position": list(light.position[:3])}
    for k in _COLOUR_KEYS:
        t[k] = list(getattr(light, k))
    if not light.directional:
        t["attenuation"] = list(light.attenuation)
        if light.range is not None:
            t["range"] = float(light.range)
    if light.shadows:
        t["shadows"] = True
    if light.shadow_map is not None:
        t["shadow_map"] = light.shadow_map
    if light.shadow_filter is not None:
        t["shadow_filter"] = light.shadow_filter
    return t


def _material_table(m: Material) -> dict:
    return {"ambient": list(m.ambient), "diffuse": list(m.diffuse), "specular": list(m.specular),
            "shininess": m.shininess}


def dumps(sf: SceneFile, base_dir=".", mesh_paths: dict | None = None) -> str:
    """TOML text of a SceneFile; load(...) of it gives the same scene back.

    File mesh paths are written relative to base_dir where possible.
    mesh_paths: {object index: path} for objects whose MeshRef is None (a mesh
    made in code); :func:`save` writes those meshes and fills this in."""
    if not isinstance(sf, SceneFile):
        raise ValidationError(f"sf: expected a clshade.scenefile.SceneFile, got {type(sf).__name__}")
    mesh_paths = mesh_paths or {}
    base_dir = Path(base_dir).resolve()
    scene = sf.scene
    lines = ["# clshade scene file (TOML); see clshade.scenefile for the format"]
    _toml_table(lines, "[image]", {"width": sf.width, "height": sf.height, "background": list(scene.background)})
    render = {"shading": sf.shading, "specular": sf.specular, "precision": sf.precision,
              "toon": sf.toon if isinstance(sf.toon, bool) else [float(x) for x in sf.toon]}
    if sf.outline is not None:
        render["outline"] = sf.outline if isinstance(sf.outline, bool) else \
            {k: list(x) if isinstance(x, (list, tuple)) else x for k, x in sf.outline.items()}
    if sf.samples != 1:
        render["samples"] = sf.samples
    _toml_table(lines, "[render]", render)
    cam = scene.camera
    camera = {"eye": list(cam.eye), "at": list(cam.at), "up": list(cam.up), "projection": cam.projection}
    camera.update({"fov_y": cam.fov_y} if cam.projection == "perspective" else {"height": cam.height})
    camera.update({"near": cam.near, "far": cam.far})
    _toml_table(lines, "[camera]", camera)

    known = {}
    for name, material in sf.material_names:
        known.setdefault(material, name)
    names: dict = {}
    for obj in scene.objects:
        if obj.material not in names:
            name = known.get(obj.material)
            if name is None or name in names.values():
                name = f"material{len(names)}"
                while name in known.values() or name in names.values():
                    name += "_"
            names[obj.material] = name
    for material, name in names.items():
        _toml_table(lines, f"[materials.{_toml_key(name)}]", _material_table(material))

    for i, (obj, ref) in enumerate(zip(scene.objects, sf.meshes)):
        t: dict = {}
        if ref is None:
            if i not in mesh_paths:
                raise ValidationError(f"objects[{i}]: its mesh was made in code and has no file; "
                                      "use save(), which writes it beside the scene file")
            ref = MeshRef(path=Path(mesh_paths[i]).resolve(), keep_normals=True)
        if ref.name is not None:
            t["mesh"] = ref.name
            if ref.args:
                t["args"] = dict(ref.args)
        else:
            try:
                t["mesh"] = Path(os.path.relpath(ref.path, base_dir)).as_posix()
            except ValueError:      # another drive (Windows)
                t["mesh"] = ref.path.as_posix()
            if ref.keep_normals:
                t["keep_normals"] = True
        if ref.crease_angle is not None:
            t["crease_angle"] = float(ref.crease_angle)
        t["material"] = names[obj.material]
        if not np.array_equal(obj.model, np.eye(4)):
            t["model"] = [list(map(float, row)) for row in obj.model]
        _toml_table(lines, "[[objects]]", t)
    for light in scene.lights:
        _toml_table(lines, "[[lights]]", _light_table(light))
    return "\n".join(lines) + "\n"


def save(sf: SceneFile | Scene, path, **settings) -> Path:
    """Write a scene file; returns its Path.

    sf: a SceneFile, or a Scene (then settings such as width, height, shading
    make the SceneFile).  Meshes made in code are written beside it as
    ``<stem>-object<i>.vtp`` (float64, with their normals)."""
    if isinstance(sf, Scene):
        sf = SceneFile(sf, **settings)
    elif settings:
        raise ValidationError(f"settings: only for a Scene; got a SceneFile and {', '.join(settings)}")
    p = atomicio.check_target(path)
    targets = {i: p.with_name(f"{p.stem}-object{i}.vtp") for i, ref in enumerate(sf.meshes) if ref is None}
    for i, target in targets.items():
        atomicio.check_target(target, f"objects[{i}]")
    text = dumps(sf, p.parent, targets)     # everything checked before the first file is written
    for i, target in targets.items():
        with atomicio.replacing(target, f"objects[{i}]") as tmp:
            sf.scene.objects[i].mesh.to_pyvista().save(str(tmp))
    atomicio.write_text(p, text)
    return p
