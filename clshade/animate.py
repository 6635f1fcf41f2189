"""Animations as batches: turntables (orbit), parameter sweeps, and their writers.

``orbit`` and ``sweep`` make lists of clshade.batch.Job; ``render_to`` runs
them through clshade.batch.render_many and writes an MP4 or GIF (imageio
with imageio-ffmpeg, the ``animate`` extra) or a numbered PNG sequence
(each worker writes its own frames with Frame.save).

Orbits turn the camera's eye about an axis through a centre: by default the
camera's target (``camera.at``), or ``center="bounds"``, the centre of the
world-space bounding box of every object (the centre of its bounding
sphere), computed here.

Sweep parameters are dotted paths into a scene file's structure:
``materials.NAME.FIELD`` (ambient, diffuse, specular, shininess; the
material of every object that uses it), ``objects[I].material.FIELD``,
``lights[I].FIELD`` (any field of the light: position, diffuse,
attenuation, cutoff, ...), ``camera.FIELD`` and ``render.KEY`` (shading,
specular, precision, toon, specialize, tiled, rasterizer, outline,
shadow_map, shadow_filter, samples: Renderer.render's settings).
"""
from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path

import numpy as np

from . import atomicio
from .batch import Job, render_many
from .errors import ValidationError

#: Video containers written by write_video (with imageio; MP4 through imageio-ffmpeg).
VIDEO_SUFFIXES = (".mp4", ".gif")
#: Renderer.render's keyword arguments a sweep may vary as render.KEY.
RENDER_KEYS = ("shading", "specular", "precision", "toon", "specialize", "tiled", "rasterizer", "outline",
               "shadow_map", "shadow_filter", "samples")
#: Of those, the ones clshade.settings.frame_settings checks (samples is clshade.antialias's).
_FRAME_SETTINGS = RENDER_KEYS[:-1]
MATERIAL_FIELDS = ("ambient", "diffuse", "specular", "shininess")

_PARAM = re.compile(r"^(?P<head>[A-Za-z_]\w*)(?:\[(?P<index>\d+)\])?(?P<rest>(?:\.[A-Za-z_]\w*)*)$")


# -- the scene a job starts from ------------------------------------------------------
def _source(scene):
    """(what a job carries, the SceneFile or None, the Scene) for a Scene,
    a SceneFile or a scene file path.  A path stays a path in the jobs:
    workers read it once each, and jobs stay small to send."""
    from . import scenefile
    from .scene import Scene
    if isinstance(scene, (str, os.PathLike)):
        from .batch import _scene_file
        sf = _scene_file(scene)        # cached: render_many hands it to its local workers
        return str(scene), sf, sf.scene
    if isinstance(scene, scenefile.SceneFile):
        return scene, scene, scene.scene
    if isinstance(scene, Scene):
        return scene, None, scene
    raise ValidationError(f"scene: expected a clshade.Scene, a SceneFile or a scene file path, "
                          f"got {type(scene).__name__}")


def _outputs(output, n: int) -> list:
    """Per-frame PNG paths: output None (frames come back), a folder (its
    frame_0000.png, ...), or a pattern with one {} field such as
    'out/turn_{:04d}.png'."""
    if output is None:
        return [None] * n
    if not isinstance(output, (str, os.PathLike)):
        raise ValidationError(f"output: expected a folder or a pattern such as 'out/f_{{:04d}}.png', "
                              f"got {type(output).__name__}")
    text = os.fspath(output)
    if "{" in text:
        try:
            paths = [Path(text.format(i)) for i in range(n)]
        except (IndexError, KeyError, ValueError) as exc:
            raise ValidationError(f"output: expected a pattern with one {{}} field for the frame number, "
                                  f"got {text!r} ({exc})") from None
        if len(set(paths)) < n:
            same = next(i for i in range(1, n) if paths[i] in paths[:i])
            raise ValidationError(f"output: the pattern {text!r} gives frames {paths.index(paths[same])} and "
                                  f"{same} the same name {str(paths[same])!r}")
        return paths
    digits = max(4, len(str(n - 1)))
    return [Path(text) / f"frame_{i:0{digits}d}.png" for i in range(n)]


def _vector3(name: str, value) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValidationError(f"{name}: expected 3 finite numbers, got {value!r}")
    return a


def bounds_center(scene) -> np.ndarray:
    """(3,) float64: the centre of the world-space bounding box of every
    object's vertices (the centre of the box's bounding sphere)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for o in scene.objects:
        p = o.mesh.vertices @ o.model[:3, :3].T + o.model[:3, 3]
        lo, hi = np.minimum(lo, p.min(axis=0)), np.maximum(hi, p.max(axis=0))
    return (lo + hi) / 2.0


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """v turned by angle (radians) about the unit axis (Rodrigues)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s + axis * np.dot(axis, v) * (1.0 - c)


def orbit_cameras(camera, frames: int, *, axis=(0.0, 1.0, 0.0), elevation=None, center=None,
                  degrees: float = 360.0) -> list:
    """frames Cameras turned about axis through center (3 numbers; None:
    camera.at) by degrees * i / frames for frame i (no repeated end frame
    for a full turn).  The eye keeps its distance from the centre;
    elevation: None keeps the eye's height along the axis, or degrees in
    (-90, 90) above the plane normal to the axis.  Every camera looks at
    the centre, with the camera's up vector and lens."""
    frames = _frames(frames)
    a = _vector3("axis", axis)
    if not np.linalg.norm(a) > 0:
        raise ValidationError("axis: expected a non-zero vector")
    a = a / np.linalg.norm(a)
    c = np.asarray(camera.at, dtype=np.float64) if center is None else _vector3("center", center)
    offset = np.asarray(camera.eye, dtype=np.float64) - c
    radius = float(np.linalg.norm(offset))
    if not radius > 0:
        raise ValidationError("center: the camera's eye is at the orbit's centre; give another center")
    if elevation is not None:
        if isinstance(elevation, bool) or not isinstance(elevation, (int, float)) or not -90 < elevation < 90:
            raise ValidationError(f"elevation: expected degrees in (-90, 90), got {elevation!r}")
        flat = offset - a * np.dot(a, offset)
        if not np.linalg.norm(flat) > 1e-12 * radius:        # the eye on the axis: any direction across it
            flat = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        flat /= np.linalg.norm(flat)
        e = math.radians(elevation)
        offset = radius * (math.cos(e) * flat + math.sin(e) * a)
    if isinstance(degrees, bool) or not isinstance(degrees, (int, float)) or not math.isfinite(degrees):
        raise ValidationError(f"degrees: expected a finite number of degrees, got {degrees!r}")
    cameras = []
    for i in range(frames):
        eye = c + _rotate(offset, a, math.radians(degrees * i / frames))
        try:
            cameras.append(dataclasses.replace(camera, eye=tuple(eye.tolist()), at=tuple(c.tolist())))
        except ValidationError as exc:
            raise ValidationError(f"axis, elevation: frame {i}'s camera is not valid ({exc}); "
                                  f"the camera's up {camera.up} must not lie along the view direction") from None
    return cameras


def _frames(frames) -> int:
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 1:
        raise ValidationError(f"frames: expected a whole number >= 1, got {frames!r}")
    return frames


def orbit(scene, frames: int, *, axis=(0.0, 1.0, 0.0), elevation=None, center="camera", degrees: float = 360.0,
          width=None, height=None, settings=None, output=None) -> list:
    """Jobs of a turntable: frames cameras about axis (see orbit_cameras).

    scene: a Scene, SceneFile or scene file path.  center: "camera" (the
    camera's target, camera.at), "bounds" (the centre of the objects'
    bounding box, bounds_center) or 3 numbers.  width, height, settings:
    as clshade.batch.Job.  output: None (frames come back), a folder or a
    pattern with one {} field (PNG paths, written by the workers)."""
    carried, _, s = _source(scene)
    if isinstance(center, str):
        if center not in ("camera", "bounds"):
            raise ValidationError(f"center: expected 'camera', 'bounds' or 3 numbers, got {center!r}")
        c = None if center == "camera" else bounds_center(s)
    else:
        c = _vector3("center", center)
    cameras = orbit_cameras(s.camera, frames, axis=axis, elevation=elevation, center=c, degrees=degrees)
    outputs = _outputs(output, len(cameras))
    return [Job(carried, width, height, dict(settings or {}), camera=cam, output=out)
            for cam, out in zip(cameras, outputs)]


# -- sweeps ------------------------------------------------------------------------
def _replace(where: str, obj, field: str, value):
    names = [f.name for f in dataclasses.fields(obj)]
    if field not in names:
        raise ValidationError(f"{where}: {type(obj).__name__} has no field {field!r} (expected one of "
                              f"{', '.join(names)})")
    try:
        return dataclasses.replace(obj, **{field: value})
    except (ValidationError, TypeError, ValueError) as exc:
        raise ValidationError(f"{where}: {exc}") from None


def _with_material(scene, indices, material):
    from .scene import Object
    objects = list(scene.objects)
    for i in indices:
        o = objects[i]
        objects[i] = Object(o.mesh, material, o.model)
    return dataclasses.replace(scene, objects=tuple(objects))


def apply_edit(scene, kwargs: dict, parameter: str, value, *, material_names=()) -> tuple:
    """(scene, render kwargs) with parameter set to value (see the module's
    docstring for the paths).  material_names: a SceneFile's (name,
    Material) pairs, for materials.NAME.  ValidationError names the
    parameter and what was expected."""
    if not isinstance(parameter, str):
        raise ValidationError(f"parameter: expected a dotted path such as 'materials.gold.shininess', "
                              f"got {type(parameter).__name__}")
    m = _PARAM.match(parameter)
    parts = m.group("rest").split(".")[1:] if m else []
    head, index = (m.group("head"), m.group("index")) if m else (None, None)
    where = parameter
    if head == "render" and index is None and len(parts) == 1:
        if parts[0] not in RENDER_KEYS:
            raise ValidationError(f"{where}: expected render.KEY with KEY one of {', '.join(RENDER_KEYS)} "
                                  f"(this renderer has no {parts[0]!r} setting)")
        from .antialias import grid_factor
        from .settings import frame_settings
        new = dict(kwargs, **{parts[0]: value})
        try:   # every setting checked now, not in a worker
            frame_settings(**{k: new[k] for k in _FRAME_SETTINGS if k in new})
            if "samples" in new:
                grid_factor(new["samples"])
        except ValidationError as exc:
            raise ValidationError(f"{where}: {exc}") from None
        return scene, new
    if head == "materials" and index is None and len(parts) == 2:
        name, field = parts
        named = dict(material_names)
        if name not in named:
            raise ValidationError(f"{where}: no material named {name!r} (the scene file's [materials]: "
                                  f"{', '.join(named) or 'none'})")
        old = named[name]
        users = [i for i, o in enumerate(scene.objects) if o.material is old]
        if not users:
            users = [i for i, o in enumerate(scene.objects) if o.material == old]
        return _with_material(scene, users, _material_field(where, old, field, value)), kwargs
    if head == "objects" and index is not None and parts[:1] == ["material"] and len(parts) == 2:
        i = int(index)
        if i >= len(scene.objects):
            raise ValidationError(f"{where}: the scene has {len(scene.objects)} objects (indices 0 to "
                                  f"{len(scene.objects) - 1})")
        new = _material_field(where, scene.objects[i].material, parts[1], value)
        return _with_material(scene, [i], new), kwargs
    if head == "lights" and index is not None and len(parts) == 1:
        i = int(index)
        if i >= len(scene.lights):
            raise ValidationError(f"{where}: the scene has {len(scene.lights)} lights"
                                  + (f" (indices 0 to {len(scene.lights) - 1})" if scene.lights else ""))
        lights = list(scene.lights)
        lights[i] = _replace(where, lights[i], parts[0], value)
        return dataclasses.replace(scene, lights=tuple(lights)), kwargs
    if head == "camera" and index is None and len(parts) == 1:
        return dataclasses.replace(scene, camera=_replace(where, scene.camera, parts[0], value)), kwargs
    raise ValidationError(f"parameter: expected materials.NAME.FIELD, objects[I].material.FIELD, "
                          f"lights[I].FIELD, camera.FIELD or render.KEY, got {parameter!r}")


def _material_field(where: str, material, field: str, value):
    if field not in MATERIAL_FIELDS:
        raise ValidationError(f"{where}: expected a material field, one of {', '.join(MATERIAL_FIELDS)}, "
                              f"got {field!r}")
    return _replace(where, material, field, value)


def sweep(scene, parameter: str, values, *, width=None, height=None, settings=None, output=None) -> list:
    """Jobs rendering scene once per value of parameter (a dotted path, see
    the module's docstring), in the order of values.  Every value is
    checked here, so a bad one fails before anything renders.  scene,
    width, height, settings, output: as for orbit."""
    carried, sf, s = _source(scene)
    if isinstance(values, (str, bytes)) or not hasattr(values, "__iter__"):
        raise ValidationError(f"values: expected a sequence of values for {parameter}, got {values!r}")
    values = list(values)
    if not values:
        raise ValidationError(f"values: expected at least one value for {parameter}")
    names = sf.material_names if sf is not None else ()
    base = dict(sf.render_kwargs() if sf is not None else {}, **(settings or {}))
    for value in values:
        apply_edit(s, base, parameter, value, material_names=names)
    outputs = _outputs(output, len(values))
    return [Job(carried, width, height, dict(settings or {}), edits=((parameter, value),), output=out)
            for value, out in zip(values, outputs)]


# -- writers ------------------------------------------------------------------------
def _rgb(frame) -> np.ndarray:
    """(H, W, 3) uint8 of a Frame (clamped to [0, 1], as Frame.save does),
    or of the (H, W, 4) uint8 array Frame.to_uint8 gave already."""
    if isinstance(frame, np.ndarray):
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] not in (3, 4):
            raise ValidationError(f"frames: expected Frames or (H, W, 3 or 4) uint8 arrays, got an array "
                                  f"{frame.dtype} {frame.shape}")
        return frame[..., :3]
    return frame.to_uint8()[..., :3]


def _imageio():
    try:
        import imageio.v2 as imageio
    except ImportError:
        raise ImportError("writing MP4 or GIF needs imageio and imageio-ffmpeg: pip install 'clshade[animate]'") \
            from None
    return imageio


def write_video(frames, path, *, fps: float = 30.0) -> Path:
    """Write an iterable of Frames (or the (H, W, 4) uint8 arrays of
    Frame.to_uint8, as render_many(..., pixels="uint8") gives them) to
    path, an .mp4 (H.264, yuv420p: even width and height) or a .gif, frame
    by frame as they come.  The file is written as every clshade output is
    (clshade.atomicio.replacing: a temporary file beside path, on disk and
    renamed over it when complete; a link or other non-file at path is
    refused, never written through); a missing folder is made.  Returns
    path.  A GIF's frames are held until
    it is closed (Pillow writes GIFs whole)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValidationError(f"path: expected a file ending in {' or '.join(VIDEO_SUFFIXES)}, got {str(path)!r}")
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not 0 < fps <= 1000:
        raise ValidationError(f"fps: expected frames per second in (0, 1000], got {fps!r}")
    if path.parent.is_dir():
        atomicio.check_target(path)     # before any frame is rendered or encoded
    imageio = _imageio()
    if suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401 - imageio's FFMPEG plugin needs it
        except ImportError:
            raise ImportError("writing MP4 needs imageio-ffmpeg: pip install 'clshade[animate]'") from None
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomicio.replacing(path) as tmp:
        _encode(imageio, frames, str(tmp), suffix, fps)
    return path


def _encode(imageio, frames, tmp: str, suffix: str, fps: float) -> None:
    """Stream frames into a new video file tmp (write_video's encoding)."""
    writer = None
    count = 0
    try:
        for frame in frames:
            rgb = _rgb(frame)
            if writer is None:
                h, w = rgb.shape[:2]
                if suffix == ".mp4":
                    if w % 2 or h % 2:
                        raise ValidationError(f"width, height: an MP4 (yuv420p) needs even sizes, got {w}x{h}")
                    # macro_block_size=1: no resizing; quality 8 of 10 (libx264 crf-like)
                    writer = imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                                pixelformat="yuv420p", macro_block_size=1, quality=8)
                else:
                    writer = imageio.get_writer(tmp, format="GIF", mode="I", duration=1000.0 / fps, loop=0)
                size = (w, h)
            elif (rgb.shape[1], rgb.shape[0]) != size:
                raise ValidationError(f"frames: every frame needs the first's size {size[0]}x{size[1]}, "
                                      f"frame {count} is {rgb.shape[1]}x{rgb.shape[0]}")
            writer.append_data(rgb)
            count += 1
        if writer is None:
            raise ValidationError("frames: expected at least one frame, got none")
        writer.close()
        writer = None
    finally:
        if writer is not None:
            try:
                writer.close()
            except Exception:
                pass


def render_to(jobs, output, *, fps: float = 30.0, **render_kwargs):
    """Render jobs (clshade.batch.render_many's keyword arguments) into
    output: an .mp4 or .gif (frames streamed into write_video; returns its
    Path), or a folder or {} pattern for a numbered PNG sequence written by
    the workers (returns the list of Paths).  Jobs must not name their own
    outputs."""
    jobs = list(jobs)
    if any(j.output is not None for j in jobs if isinstance(j, Job)):
        raise ValidationError("jobs: render_to chooses the outputs; make the jobs without output=")
    if Path(output).suffix.lower() in VIDEO_SUFFIXES:
        # the workers encode the frames for display (pixels="uint8"), not the one process writing the video
        render_kwargs.setdefault("pixels", "uint8")
        return write_video(render_many(jobs, **render_kwargs), output, fps=fps)
    outputs = _outputs(output, len(jobs))
    jobs = [dataclasses.replace(j, output=o) if isinstance(j, Job) else j for j, o in zip(jobs, outputs)]
    return list(render_many(jobs, **render_kwargs))
