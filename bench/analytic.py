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


class _Sphere:
    """The exact sphere and lighting of a scene's one object, in eye space."""

    def __init__(self, scene, width: int, height: int, material=None):
        cam = scene.camera
        if cam.projection != "perspective":
            raise ValueError("analytic.sphere_image: perspective cameras only")
        obj = scene.objects[0]
        self.material = material or obj.material
        model = np.asarray(obj.model, float)
        if not np.allclose(model[:3, :3] @ model[:3, :3].T, np.eye(3)):
            raise ValueError("analytic.sphere_image: the object's model matrix must be rigid")
        self.radius = float(np.max(np.linalg.norm(obj.mesh.vertices, axis=1)))
        view = np.asarray(cam.view, float)
        self.centre = (view @ model @ np.array([0.0, 0.0, 0.0, 1.0]))[:3]
        self.lights = _eye_lights(scene.lights, view)
        self.near = cam.near
        self.tan_y = np.tan(np.radians(cam.fov_y) / 2)
        self.tan_x = self.tan_y * width / height
        self.width, self.height = width, height
        self.background = np.asarray(scene.background, float)

    def shade(self, xs: np.ndarray, ys: np.ndarray, specular: str, toon) -> tuple:
        """(RGBA (..., 4) float64, hit (...) bool) of the eye rays through window
        points xs, ys (broadcast together; pixel units, y down)."""
        ndc_x = 2.0 * xs / self.width - 1.0
        ndc_y = 1.0 - 2.0 * ys / self.height
        dx, dy = np.broadcast_arrays(ndc_x * self.tan_x, ndc_y * self.tan_y)
        d = np.stack([dx, dy, -np.ones_like(dx)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        # |t d - c|^2 = r^2 with |d| = 1: t = d.c - sqrt((d.c)^2 - |c|^2 + r^2), the nearer hit
        b = d @ self.centre
        disc = b * b - self.centre @ self.centre + self.radius * self.radius
        t = b - np.sqrt(np.maximum(disc, 0))
        hit = (disc >= 0) & (t > self.near)
        out = np.empty(d.shape[:-1] + (4,))
        out[:] = self.background
        if np.any(hit):
            p = t[hit][:, None] * d[hit]
            out[hit] = reference.shade_points(p, p - self.centre, self.material, self.lights,
                                              specular=specular, toon=toon)
        return out, hit


def sphere_image(scene, width: int, height: int, samples: int = 4, *, material=None, specular="blinn",
                 toon=None, rows_per_chunk: int = 64):
    """(colour (H, W, 4) float64, coverage (H, W) in [0, 1]) of the scene's
    one object taken as the exact sphere its mesh approximates: centre at
    the model's origin, radius = the largest vertex distance from it (a
    UV sphere's vertices lie on the sphere).  material: the object's unless
    given; toon: as shade_points' (None: no bands)."""
    sphere = _Sphere(scene, width, height, material)
    offsets = (np.arange(samples) + 0.5) / samples          # inside each pixel
    color = np.empty((height, width, 4))
    coverage = np.empty((height, width))
    xs = (np.arange(width)[:, None] + offsets[None, :]).ravel()          # (W * s) subsample columns
    for r0 in range(0, height, rows_per_chunk):
        r1 = min(r0 + rows_per_chunk, height)
        ys = (np.arange(r0, r1)[:, None] + offsets[None, :]).ravel()     # (rows * s) subsample rows
        sub, hit = sphere.shade(xs[None, :], ys[:, None], specular, toon)
        # mean over each pixel's s x s block
        color[r0:r1] = sub.reshape(r1 - r0, samples, width, samples, 4).mean(axis=(1, 3))
        coverage[r0:r1] = hit.reshape(r1 - r0, samples, width, samples).mean(axis=(1, 3))
    return color, coverage


def near_silhouette(coverage: np.ndarray) -> np.ndarray:
    """(H, W) bool: the pixels within one pixel of both a hit and a miss of
    coverage (from sphere_image).  The true outline crosses none of the
    others: a pixel it crosses has, in its 3 x 3 neighbourhood, subsamples on
    both sides of it (the outline is a circle hundreds of pixels across and
    the subsamples are at most 1/2 pixel apart), so every pixel whose
    coverage a finer grid could change is in the mask."""
    def grow(m):
        p = np.pad(m, 1)
        h, w = m.shape
        return np.logical_or.reduce([p[i:i + h, j:j + w] for i in range(3) for j in range(3)])
    return grow(coverage > 0.0) & grow(coverage < 1.0)


def refine_edges(scene, color: np.ndarray, coverage: np.ndarray, mask: np.ndarray, samples: int, *,
                 material=None, specular="blinn", toon=None, pixels_per_chunk: int = 4096) -> tuple:
    """(colour, coverage) of sphere_image with the pixels of mask (H, W) bool
    recomputed at samples x samples subsamples: a high-sample reference where
    it matters (the outline) at the cost of a few thousand pixels."""
    height, width = coverage.shape
    sphere = _Sphere(scene, width, height, material)
    offsets = (np.arange(samples) + 0.5) / samples
    color, coverage = color.copy(), coverage.copy()
    rows, cols = np.nonzero(mask)
    for i0 in range(0, rows.size, pixels_per_chunk):
        r, c = rows[i0:i0 + pixels_per_chunk], cols[i0:i0 + pixels_per_chunk]
        ys = (r[:, None, None] + offsets[None, :, None])                 # (n, s, 1)
        xs = (c[:, None, None] + offsets[None, None, :])                 # (n, 1, s)
        sub, hit = sphere.shade(xs, ys, specular, toon)
        color[r, c] = sub.mean(axis=(1, 2))
        coverage[r, c] = hit.mean(axis=(1, 2))
    return color, coverage


def regions(coverage: np.ndarray) -> dict:
    """Boolean masks of the interior (every subsample hits), the silhouette
    (some do) and the whole image."""
    return {"interior": coverage >= 1.0, "silhouette": (coverage > 0.0) & (coverage < 1.0),
            "all": np.ones(coverage.shape, bool)}
