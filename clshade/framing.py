"""Framing: a camera that shows a scene's bounding sphere whole (Camera.fit).

The bounding sphere is centred on the world-space bounding box of every
object's transformed vertices, with the radius to the farthest vertex.  A
perspective camera is placed on the line through the centre along
-direction, at the distance where the sphere (times margin) just fits the
narrower of the vertical and horizontal fields of view; an orthographic one
gets a view height that does the same.  near and far enclose the sphere.
"""
from __future__ import annotations

import numpy as np

from . import validate as v
from .errors import ValidationError


def bounding_sphere(objects) -> tuple[np.ndarray, float]:
    """(centre (3,) float64, radius) of the objects' world-space vertices.

    objects: a Scene, an Object, or a sequence of Objects."""
    from .scene import Object, Scene
    from .transforms import transform_points
    if isinstance(objects, Scene):
        objects = objects.objects
    elif isinstance(objects, Object):
        objects = (objects,)
    try:
        objects = list(objects)
    except TypeError:
        raise ValidationError(f"scene_or_objects: expected a clshade.Scene or a sequence of clshade.Object, "
                              f"got {type(objects).__name__}") from None
    if not objects or not all(isinstance(o, Object) for o in objects):
        raise ValidationError("scene_or_objects: expected a clshade.Scene or a non-empty sequence of "
                              "clshade.Object")
    pts = np.concatenate([transform_points(o.model, o.mesh.vertices) for o in objects])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2.0
    return centre, float(np.max(np.linalg.norm(pts - centre, axis=1)))


def fit(scene_or_objects, *, direction=(0.0, 0.0, -1.0), up=(0.0, 1.0, 0.0), fov_y=45.0, margin=1.1,
        aspect=1.0, projection="perspective"):
    """A clshade.Camera looking along direction at the bounding sphere of
    scene_or_objects, which it shows whole with margin (>= 1: the sphere's
    radius times margin fits the view) on an image of width/height aspect."""
    from .scene import Camera
    d = v.unit_vector("direction", direction, "view direction")
    fov = v.scalar("fov_y", fov_y, minimum=0.0, exclusive_minimum=True)
    if not fov < 180:
        raise ValidationError(f"fov_y: expected degrees in (0, 180), got {fov:g}")
    # at most a million radii: beyond, the camera would stand where float coordinates fail
    margin = v.scalar("margin", margin, minimum=1.0, maximum=1e6)
    aspect = v.scalar("aspect", aspect, minimum=0.0, exclusive_minimum=True)
    v.choice("projection", projection, ("perspective", "orthographic"))
    centre, radius = bounding_sphere(scene_or_objects)
    r = (radius if radius > 0 else 1.0) * margin
    if projection == "perspective":
        half = np.radians(fov) / 2.0
        half = min(half, np.arctan(np.tan(half) * aspect))     # a portrait image: the horizontal view is narrower
        dist = r / np.sin(half)
        eye = centre - d * dist
        return Camera(tuple(eye), tuple(centre), up, "perspective", fov_y=fov,
                      near=max(dist - r, dist * 1e-3), far=dist + r)
    height = 2.0 * r / min(aspect, 1.0)
    eye = centre - d * 2.0 * r
    return Camera(tuple(eye), tuple(centre), up, "orthographic", height=height, near=r * 1e-3, far=3.0 * r)
