"""Float64 numpy reference of the lighting model: the oracle of the tests.

Written from docs/design.md's equations, independently of kernels/lighting.h
(it reads the Light and Material objects itself, not the packed arrays).  The
numerical contract's constants are the kernels' own (clshade.abi): both sides
must agree on the answer at every singularity.
"""
from __future__ import annotations

import numpy as np

from . import validate as v
from .errors import ValidationError
from .abi import ATT_MIN_DENOM, GEOM_EPS, HALF_EPS, SPOT_EDGE_EPS  # noqa: F401 - the contract
from .packing import check_lights, check_material, toon_bands
from .scene import SpotLight
from .settings import PRECISIONS, SHADINGS, SPECULAR_MODELS, VIEWERS


def _unit(vec: np.ndarray):
    """Unit vectors of (N, 3) rows and their lengths; rows with no direction give 0, 0."""
    m = np.max(np.abs(vec), axis=1)
    ok = m > GEOM_EPS
    scaled = vec / np.where(ok, m, 1.0)[:, None]
    length = np.sqrt(np.sum(scaled * scaled, axis=1))
    unit = np.where(ok[:, None], scaled / np.where(ok, length, 1.0)[:, None], 0.0)
    return unit, np.where(ok, m * length, 0.0)


def _pow01(x: np.ndarray, y: float) -> np.ndarray:
    """x**y for x in [0, 1] with x**0 = 1 and 0**y = 0 (y > 0)."""
    if y == 0:
        return np.ones_like(x)
    with np.errstate(under="ignore"):
        return np.where(x > 0, np.power(np.maximum(x, 0.0), y), 0.0)


def _dot(a, b):
    return np.sum(a * b, axis=1)


def shade_points(positions, normals, material, lights, *, specular="blinn", toon=None,
                 precision="float", viewer="local") -> np.ndarray:
    """Reference lighting at eye-space points; same signature as Renderer.shade_points.

    positions, normals: (N, 3); lights in eye space.  viewer: "local" (E =
    normalize(-p), perspective cameras) or "infinite" (E = (0, 0, 1),
    orthographic cameras).  Always computes in float64 and returns (N, 4)
    float64 (precision is accepted and ignored)."""
    p = v.finite_array("positions", positions, (None, 3))
    n = v.finite_array("normals", normals, (p.shape[0], 3))
    material = check_material(material)
    lights = check_lights(lights)
    v.choice("specular", specular, SPECULAR_MODELS)
    v.choice("precision", precision, PRECISIONS)
    v.choice("viewer", viewer, VIEWERS)
    bands = toon_bands(toon)

    N, has_normal = _unit(n)
    has_normal = has_normal > 0
    if viewer == "infinite":                          # parallel view rays along -z
        E = np.broadcast_to([0.0, 0.0, 1.0], p.shape)
    else:
        E, e_len = _unit(-p)
        E = np.where((e_len > 0)[:, None], E, N)      # point at the eye: look along N
    ka, kd, ks = (np.asarray(c[:3]) for c in (material.ambient, material.diffuse, material.specular))
    rgb = np.zeros((p.shape[0], 3))
    for light in lights:
        pos = np.asarray(light.position, dtype=np.float64)
        window = np.ones(p.shape[0])
        if pos[3] == 0:
            L, _ = _unit(np.broadcast_to(pos[:3], p.shape))
            att = np.ones(p.shape[0])
        else:
            L, d = _unit(pos[:3] - p)
            L = np.where((d > 0)[:, None], L, N)       # light at the point: L = N
            kc, kl, kq = light.attenuation
            att = 1.0 / np.maximum(kc + kl * d + kq * d * d, ATT_MIN_DENOM)
            if light.range is not None:
                # the range window, which takes the whole light (ambient too) to 0 at d = range
                window = np.clip(1.0 - (d / light.range) ** 4, 0.0, 1.0) ** 2
        rgb += window[:, None] * ka * np.asarray(light.ambient[:3])
        if light.kind == "spot":
            cos_phi = -_dot(L, np.asarray(light.direction))
            inside = cos_phi >= light.cos_cutoff - SPOT_EDGE_EPS
            spot = np.where(inside, _pow01(np.clip(cos_phi, 0, 1), light.exponent), 0.0)
        else:
            spot = np.ones(p.shape[0])
        ldotn = _dot(L, N)
        diffuse = np.clip(ldotn, 0.0, 1.0)
        if bands is not None:
            diffuse = np.zeros_like(ldotn)
            for edge in bands:                           # ascending: the highest edge reached wins
                diffuse = np.where(ldotn >= edge, edge, diffuse)
        if specular == "phong":
            R = 2.0 * ldotn[:, None] * N - L
            spec = _pow01(np.clip(_dot(R, E), 0.0, 1.0), material.shininess)
        else:
            h = L + E
            H, _ = _unit(h)
            spec = _pow01(np.clip(_dot(N, H), 0.0, 1.0), material.shininess)
            spec = np.where(np.max(np.abs(h), axis=1) > HALF_EPS, spec, 0.0)
        spec = np.where(ldotn > 0, spec, 0.0)
        s = np.where(has_normal, att * spot * window, 0.0)[:, None]
        rgb += s * (diffuse[:, None] * kd * np.asarray(light.diffuse[:3])
                    + spec[:, None] * ks * np.asarray(light.specular[:3]))
    alpha = np.full((p.shape[0], 1), material.diffuse[3])
    return np.concatenate([rgb, alpha], axis=1)


def render(scene, width: int, height: int, shading: str = "phong", specular: str = "blinn",
           toon=True):
    """Reference frame: the host G-buffer (float64) lit by shade_points above.

    Returns (color (H, W, 4) float64, gbuffer).  Gouraud interpolates the
    reference vertex colours with the G-buffer barycentrics; flat looks up the
    reference face colours by face id."""
    from .geometry import eye_space_geometry
    from .raster import rasterize

    v.choice("shading", shading, SHADINGS)
    if shading == "toon" and toon_bands(toon) is None:
        raise ValidationError("toon: shading='toon' needs bands")
    geom = eye_space_geometry(scene)
    gb = rasterize(geom, scene.camera.projection_matrix(width / height), width, height, dtype=np.float64)
    lights = tuple(_to_eye(light, scene.camera.view) for light in scene.lights)
    # an orthographic camera's viewer is at infinity (E = (0, 0, 1)), as in the kernels
    viewer = "infinite" if scene.camera.projection == "orthographic" else "local"
    color = np.empty((height, width, 4))
    color[:] = scene.background
    covered = gb.face_id >= 0
    face = gb.face_id[covered]
    mats = geom.face_material[face]
    for m_index, material in enumerate(geom.materials):
        sel = mats == m_index
        if shading in ("phong", "toon"):
            pts = gb.position[covered][sel]
            nrm = gb.normal[covered][sel]
            lit = shade_points(pts, nrm, material, lights, specular=specular,
                               toon=toon if shading == "toon" else None, viewer=viewer)
        elif shading == "gouraud":
            corners = geom.faces[face[sel]]
            vcol = shade_points(geom.vertices, geom.vertex_normals, material, lights, specular=specular,
                               viewer=viewer)
            bary = gb.barycentric[covered][sel]
            lit = np.einsum("ni,nij->nj", bary, vcol[corners])
        else:
            fcol = shade_points(geom.face_centroids, geom.face_normals, material, lights, specular=specular,
                               viewer=viewer)
            lit = fcol[face[sel]]
        block = color[covered]
        block[sel] = lit
        color[covered] = block
    return color, gb


def _to_eye(light, view: np.ndarray):
    """The same light with position (and spot direction) moved to eye space."""
    import dataclasses
    pos = view @ np.asarray(light.position)
    changes = {"position": tuple(pos.tolist())}
    if isinstance(light, SpotLight):
        changes["direction"] = tuple((view[:3, :3] @ np.asarray(light.direction)).tolist())
    return dataclasses.replace(light, **changes)
