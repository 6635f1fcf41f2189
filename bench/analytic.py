"""The analytic reference image of a sphere: no tessellation at all.

Per pixel, s x s subsamples on a regular grid inside the pixel; per
subsample, the eye ray (perspective camera, pixel centres at +0.5 as
clshade's rasterizer puts them) is intersected with the exact sphere in
float64, and the hit is lit with its exact normal by
clshade.reference.shade_points (the float64 oracle of the lighting model).
A subsample that misses takes the background.  A pixel's colour is the mean
of its subsamples: the box-filtered image of the true sphere, which a
one-sample rasterizer can only approach.

coverage (the share of a pixel's subsamples that hit) splits the image into
interior pixels (every subsample hits) and silhouette pixels (some do):
tessellation error inside the disc and edge error (aliasing, the polygon's
inscribed outline) are reported apart.

Written for the bench alone: it uses neither clshade.raster nor
clshade.geometry, so that the reference shares no code with what it
judges."""
from __future__ import annotations

import dataclasses

import numpy as np

from clshade import reference


def _eye_lights(lights, view):
    """The scene's lights in eye space (what shade_points expects)."""
    out = []
    for light in lights:
        pos = view @ np.asarray(light.position, float)
        changes = {"position": tuple(pos)}
        if getattr(light, "direction", None) is not None:
            changes["direction"] = tuple(view[:3, :3] @ np.asarray(light.direction, float))
        out.append(dataclasses.replace(light, **changes))
    return out


def sphere_image(scene, width: int, height: int, samples: int = 4, *, material=None, specular="blinn",
                 toon=None, rows_per_chunk: int = 64):
    """(colour (H, W, 4) float64, coverage (H, W) in [0, 1]) of the scene's
    one object taken as the exact sphere its mesh approximates: centre at
    the model's origin, radius = the largest vertex distance from it (a
    UV sphere's vertices lie on the sphere).  material: the object's unless
    given; toon: as shade_points' (None: no bands)."""
    cam = scene.camera
    if cam.projection != "perspective":
        raise ValueError("analytic.sphere_image: perspective cameras only")
    obj = scene.objects[0]
    material = material or obj.material
    model = np.asarray(obj.model, float)
    if not np.allclose(model[:3, :3] @ model[:3, :3].T, np.eye(3)):
        raise ValueError("analytic.sphere_image: the object's model matrix must be rigid")
    radius = float(np.max(np.linalg.norm(obj.mesh.vertices, axis=1)))
    view = np.asarray(cam.view, float)
    centre = (view @ model @ np.array([0.0, 0.0, 0.0, 1.0]))[:3]
    lights = _eye_lights(scene.lights, view)
    tan_y = np.tan(np.radians(cam.fov_y) / 2)
    tan_x = tan_y * width / height
    offsets = (np.arange(samples) + 0.5) / samples          # inside each pixel
    color = np.empty((height, width, 4))
    coverage = np.empty((height, width))
    bg = np.asarray(scene.background, float)
    xs = (np.arange(width)[:, None] + offsets[None, :]).ravel()          # (W * s) subsample columns
    ndc_x = 2.0 * xs / width - 1.0
    for r0 in range(0, height, rows_per_chunk):
        r1 = min(r0 + rows_per_chunk, height)
        ys = (np.arange(r0, r1)[:, None] + offsets[None, :]).ravel()     # (rows * s) subsample rows
        ndc_y = 1.0 - 2.0 * ys / height
        dx = np.broadcast_to(ndc_x[None, :] * tan_x, (ys.size, xs.size))
        dy = np.broadcast_to(ndc_y[:, None] * tan_y, (ys.size, xs.size))
        d = np.stack([dx, dy, -np.ones_like(dx)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        # |t d - c|^2 = r^2 with |d| = 1: t = d.c - sqrt((d.c)^2 - |c|^2 + r^2), the nearer hit
        b = d @ centre
        disc = b * b - centre @ centre + radius * radius
        hit = (disc >= 0) & (b - np.sqrt(np.maximum(disc, 0)) > cam.near)
        t = b - np.sqrt(np.maximum(disc, 0))
        sub = np.empty(d.shape[:2] + (4,))
        sub[:] = bg
        if np.any(hit):
            p = t[hit][:, None] * d[hit]
            sub[hit] = reference.shade_points(p, p - centre, material, lights, specular=specular, toon=toon)
        # mean over each pixel's s x s block
        sub = sub.reshape(r1 - r0, samples, width, samples, 4)
        color[r0:r1] = sub.mean(axis=(1, 3))
        coverage[r0:r1] = hit.reshape(r1 - r0, samples, width, samples).mean(axis=(1, 3))
    return color, coverage


def regions(coverage: np.ndarray) -> dict:
    """Boolean masks of the interior (every subsample hits), the silhouette
    (some do) and the whole image."""
    return {"interior": coverage >= 1.0, "silhouette": (coverage > 0.0) & (coverage < 1.0),
            "all": np.ones(coverage.shape, bool)}
