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


def _unit(vec: np.ndarray, floor: float = GEOM_EPS):
    """Unit vectors of (N, 3) rows and their lengths; rows with no direction
    (largest component at most floor) give 0, 0."""
    m = np.max(np.abs(vec), axis=1)
    ok = m > floor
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


#: Ray-cast shadows: a hit closer to the point than this fraction of the
#: way to a positional light (or than this distance, for a directional
#: light) is the point's own surface, not an occluder.
RAY_T_MIN = 1e-6
#: Points and triangles tested at once (memory: about 100 bytes per pair).
RAY_CHUNK = 1 << 20


def ray_visibility(points, light, triangles) -> np.ndarray:
    """(N,) bool: whether each point sees the light, by an exact ray cast.

    points: (N, 3) float64; light: a PointLight or SpotLight in the same
    space as points and triangles; triangles: (T, 3, 3) float64 corners.
    A ray from the point towards the light (up to the light for a positional
    one, without end for a directional one) is tested against every triangle,
    both sides (Moeller-Trumbore in float64, brute force, chunked); hits
    with t <= RAY_T_MIN are the point's own surface.  Only the light's
    position matters here: the cone and the range are the lighting's."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    tri = np.asarray(triangles, np.float64).reshape(-1, 3, 3)
    pos = np.asarray(light.position, np.float64)
    directional = pos[3] == 0
    lit = np.ones(p.shape[0], bool)
    if tri.shape[0] == 0 or p.shape[0] == 0:
        return lit
    v0 = tri[:, 0]
    e1 = tri[:, 1] - v0
    e2 = tri[:, 2] - v0
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1)
    step = max(1, RAY_CHUNK // tri.shape[0])
    for start in range(0, p.shape[0], step):
        o = p[start:start + step]
        d = np.broadcast_to(pos[:3] / np.linalg.norm(pos[:3]), o.shape) if directional else pos[:3] - o
        h = np.cross(d[:, None, :], e2[None, :, :])                         # (P, T, 3)
        det = np.einsum("ptk,tk->pt", h, e1)
        ok = np.abs(det) > 1e-14 * scale[None, :] * np.linalg.norm(d, axis=1)[:, None]
        inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
        svec = o[:, None, :] - v0[None, :, :]
        u = np.einsum("ptk,ptk->pt", svec, h) * inv
        q = np.cross(svec, e1[None, :, :])
        w = np.einsum("ptk,ptk->pt", q, d[:, None, :]) * inv
        t = np.einsum("ptk,tk->pt", q, e2) * inv
        hit = ok & (u >= 0) & (w >= 0) & (u + w <= 1) & (t > RAY_T_MIN)
        if not directional:
            hit &= t < 1.0
        lit[start:start + step] = ~hit.any(axis=1)
    return lit


def shade_points(positions, normals, material, lights, *, specular="blinn", toon=None,
                 precision="float", viewer="local", visibility=None) -> np.ndarray:
    """Reference lighting at eye-space points; same signature as Renderer.shade_points.

    positions, normals: (N, 3); lights in eye space.  A normal of any
    non-zero length lights as its direction (Renderer.shade_points makes
    the normals it is given unit length on the host); a zero normal has
    none: ambient only.  The rest as _shade_surface."""
    p = v.finite_array("positions", positions, (None, 3))
    n = v.finite_array("normals", normals, (p.shape[0], 3))
    return _shade_surface(p, _unit(n, 0.0)[0], material, lights, specular=specular, toon=toon,
                          precision=precision, viewer=viewer, visibility=visibility)


def _shade_surface(positions, normals, material, lights, *, specular="blinn", toon=None,
                   precision="float", viewer="local", visibility=None) -> np.ndarray:
    """Reference lighting at eye-space points with normals as the kernels see
    them on a surface (a frame's interpolated normals): a normal whose
    largest component is at most GEOM_EPS has no direction.

    positions, normals: (N, 3); lights in eye space.  viewer: "local" (E =
    normalize(-p), perspective cameras) or "infinite" (E = (0, 0, 1),
    orthographic cameras).  visibility: None, or per light None or (N,)
    weights in [0, 1] of its diffuse and specular (shadows; its ambient is
    kept).  Always computes in float64 and returns (N, 4) float64
    (precision is accepted and ignored)."""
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
    for index, light in enumerate(lights):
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
        if visibility is not None and visibility[index] is not None:
            s = s * np.asarray(visibility[index], np.float64).reshape(-1, 1)
        rgb += s * (diffuse[:, None] * kd * np.asarray(light.diffuse[:3])
                    + spec[:, None] * ks * np.asarray(light.specular[:3]))
    alpha = np.full((p.shape[0], 1), material.diffuse[3])
    return np.concatenate([rgb, alpha], axis=1)


def render(scene, width: int, height: int, shading: str = "phong", specular: str = "blinn",
           toon=True):
    """Reference frame: the host G-buffer (float64) lit by shade_points above.

    Returns (color (H, W, 4) float64, gbuffer).  Gouraud interpolates the
    reference vertex colours with the G-buffer barycentrics; flat looks up the
    reference face colours by face id.  Lights with shadows=True get exact
    shadows at the lit points (ray_visibility against every triangle)."""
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
    triangles = geom.vertices[geom.faces]

    made = {}

    def shadows(points):
        # the mesh's points are the same for every material: cast their rays once
        key = id(points)
        if key not in made:
            made[key] = (points, [ray_visibility(points, light, triangles).astype(np.float64)
                                  if getattr(light, "shadows", False) else None for light in lights])
        return made[key][1]
    for m_index, material in enumerate(geom.materials):
        sel = mats == m_index
        if shading in ("phong", "toon"):
            pts = gb.position[covered][sel]
            nrm = gb.normal[covered][sel]
            lit = _shade_surface(pts, nrm, material, lights, specular=specular,
                                 toon=toon if shading == "toon" else None, viewer=viewer, visibility=shadows(pts))
        elif shading == "gouraud":
            corners = geom.faces[face[sel]]
            vcol = _shade_surface(geom.vertices, geom.vertex_normals, material, lights, specular=specular,
                                  viewer=viewer, visibility=shadows(geom.vertices))
            bary = gb.barycentric[covered][sel]
            lit = np.einsum("ni,nij->nj", bary, vcol[corners])
        else:
            fcol = _shade_surface(geom.face_centroids, geom.face_normals, material, lights, specular=specular,
                                  viewer=viewer, visibility=shadows(geom.face_centroids))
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
