"""Toon outlines found in the G-buffer (kernels/outline.cl): settings, plan line, launch.

``render(..., outline=...)`` takes None (no outline: nothing is built or
enqueued, the frame is the same as without the argument), True (silhouettes
and creases with the defaults below) or a table with any of these keys:

================  ==========================================================
silhouette        draw where a pixel borders empty space, another object, or
                  a farther face of its object by a depth jump (bool)
crease            draw where neighbouring faces of an object turn by more
                  than normal_threshold (bool)
width             line width in pixels, 1 to MAX_WIDTH (int)
color             RGB or RGBA of the line; alpha blends it over the shading
depth_threshold   a depth jump is a distance along the view axis beyond this
                  fraction of the nearer pixel's, per pixel apart (> 0)
normal_threshold  degrees between the faces' normals, in (0, 180)
================  ==========================================================

The kernel runs after the shading mode's kernels, on the colour in place; it
reads face ids, object (material) ids, depth and, by face id, each face's
eye-space normal, so flat, Gouraud, Phong and toon frames get the same lines.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import validate as v
from .errors import ValidationError

#: The widest line the kernel draws, in pixels.
MAX_WIDTH = 4
#: Defaults of every key of an outline table (outline=True takes them all).
DEFAULTS = {"silhouette": True, "crease": True, "width": 1, "color": (0.0, 0.0, 0.0, 1.0),
            "depth_threshold": 0.1, "normal_threshold": 30.0}
_SILHOUETTE, _CREASE = 1, 2         # outline.cl's flags


@dataclass(frozen=True)
class Outline:
    """One frame's validated outline settings (see the module's table);
    color: RGBA tuple."""
    silhouette: bool
    crease: bool
    width: int
    color: tuple
    depth_threshold: float
    normal_threshold: float

    @property
    def flags(self) -> int:
        return (_SILHOUETTE if self.silhouette else 0) | (_CREASE if self.crease else 0)

    def describe(self) -> str:
        kinds = " and ".join(k for k, on in (("silhouettes", self.silhouette), ("creases", self.crease)) if on)
        return (f"{kinds}, {self.width} px, depth jump > {self.depth_threshold:g} of depth, "
                f"normals > {self.normal_threshold:g} degrees apart")


def check_outline(outline) -> Outline | None:
    """None (or False) -> None; True -> the defaults; a dict -> the defaults
    updated by its keys.  ValidationError names the bad key."""
    if outline is None or outline is False:
        return None
    if outline is True:
        table = {}
    elif isinstance(outline, dict):
        table = outline
    else:
        raise ValidationError(f"outline: expected None, True or a table with keys {', '.join(DEFAULTS)}, "
                              f"got {type(outline).__name__}")
    unknown = [k for k in table if k not in DEFAULTS]
    if unknown:
        raise ValidationError(f"outline.{unknown[0]}: unknown key; expected one of {', '.join(DEFAULTS)}")
    t = dict(DEFAULTS, **table)
    for key in ("silhouette", "crease"):
        if not isinstance(t[key], (bool, np.bool_)):
            raise ValidationError(f"outline.{key}: expected true or false, got {t[key]!r}")
    if not (t["silhouette"] or t["crease"]):
        raise ValidationError("outline.silhouette, outline.crease: both are false, so there is nothing to "
                              "draw; use outline=None for no outline")
    width = t["width"]
    if isinstance(width, bool) or not isinstance(width, (int, np.integer)) or not 1 <= width <= MAX_WIDTH:
        raise ValidationError(f"outline.width: expected an integer number of pixels in [1, {MAX_WIDTH}], "
                              f"got {width!r}")
    color = tuple(v.rgba("outline.color", t["color"]).tolist())
    depth = v.scalar("outline.depth_threshold", t["depth_threshold"], minimum=0.0, exclusive_minimum=True)
    angle = v.scalar("outline.normal_threshold", t["normal_threshold"], minimum=0.0, exclusive_minimum=True)
    if not angle < 180:
        raise ValidationError(f"outline.normal_threshold: expected degrees in (0, 180), got {angle:g}")
    return Outline(bool(t["silhouette"]), bool(t["crease"]), int(width), color, depth, angle)


def feature(outline: Outline | None):
    """The plan's line for the outline (clshade.plan.Feature)."""
    from .plan import Feature
    if outline is None:
        return Feature("outline", False, "not asked for: outline=None")
    return Feature("outline", True, outline.describe() + "; its own kernel after shading")


def build(programs, precision: str):
    """The outline kernel for a precision (its own program: the lighting
    variants are the same with or without an outline)."""
    return programs.kernels("outline.cl", ("-DCLSHADE_DOUBLE",) if precision == "double" else ())["outline"]


def launch_args(memory, job, geometry, gbuffer, color) -> dict:
    """outline.cl's arguments by name (clshade.abi.KERNELS['outline']) for a
    frame: job a clshade.shading.FrameJob with settings.outline set, geometry
    the frame's eye-space geometry (its face normals), color the device colour."""
    o, real = job.settings.outline, job.settings.real
    p = job.scene.camera.projection_matrix(job.width / job.height)
    c = o.color
    return {"image_width": job.width, "image_height": job.height,
            "face_id": memory.upload(gbuffer.face_id.reshape(-1)),
            "material_id": memory.upload(gbuffer.material_id.reshape(-1)),
            "depth": memory.upload(np.ascontiguousarray(gbuffer.depth.reshape(-1), dtype=real)),
            "face_normal": memory.upload(np.ascontiguousarray(geometry.face_normals, dtype=real).reshape(-1)),
            "p22": real(p[2, 2]), "p23": real(p[2, 3]), "p32": real(p[3, 2]), "p33": real(p[3, 3]),
            "depth_threshold": real(o.depth_threshold), "cos_normal": real(np.cos(np.radians(o.normal_threshold))),
            "line_width": o.width, "flags": o.flags,
            "outline_r": real(c[0]), "outline_g": real(c[1]), "outline_b": real(c[2]), "outline_a": real(c[3]),
            "color": color}
