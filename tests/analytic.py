"""Analytic frame oracle: closed-form ray casting of planes, spheres,
ellipsoids and boxes, independent of the library's geometry pipeline.

It neither imports nor calls clshade.raster, clshade.geometry, clshade.clip
or clshade.transforms (nor the Camera's matrices): the camera basis, the
pixel rays, the intersections and the normals are all worked out here from
the Camera's public parameters (eye, at, up, fov_y or height, near, far), so
a rasterizer cannot agree with it through a shared mistake.  Hit points are lit with clshade.reference
.shade_points, the float64 lighting oracle (not under test here), with the
viewer this module decides: at the eye for perspective cameras, at infinity,
E = (0, 0, 1), for orthographic ones.

Each shape gives the library a tessellation (Mesh and model matrix) and
knows its tessellation's worst deviation from the true surface (chord
error), from which the tests derive their tolerances (see frame_bounds).

Conventions: pixel (x, y) has its centre at (x + 0.5, y + 0.5), row 0 at the
top; eye space looks down -z.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

import clshade
from clshade import reference


# -- camera -------------------------------------------------------------------

def view_basis(camera):
    """(R (3, 3), eye (3,)) float64: eye-space p = R (x - eye) for world x.

    Rows of R: right s = f x up / |f x up|, true up u = s x f, back -f, with
    f = (at - eye) / |at - eye| (the camera looks down -z)."""
    eye, at, up = (np.asarray(c, dtype=np.float64) for c in (camera.eye, camera.at, camera.up))
    f = (at - eye) / np.linalg.norm(at - eye)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    return np.stack([s, np.cross(s, f), -f]), eye


def pixel_size(camera, height, depth):
    """World size of one pixel at eye distance depth (an array), float64."""
    if camera.projection == "orthographic":
        return np.full_like(np.asarray(depth, dtype=np.float64), camera.height / height)
    return 2.0 * math.tan(math.radians(camera.fov_y) / 2.0) * np.asarray(depth) / height


def pixel_rays(camera, width, height):
    """Eye-space origins and unit directions, (H, W, 3) float64 each, of the
    rays through the pixel centres.

    Perspective: from the eye (the origin) towards (sx tan(fov/2) aspect,
    sy tan(fov/2), -1); orthographic: from (sx h/2 aspect, sy h/2, 0) along
    -z, where sx = 2 (x + 0.5) / W - 1 and sy = 1 - 2 (y + 0.5) / H."""
    aspect = width / height
    sx = (np.arange(width) + 0.5) / width * 2.0 - 1.0
    sy = 1.0 - (np.arange(height) + 0.5) / height * 2.0
    SX, SY = np.meshgrid(sx, sy)
    if camera.projection == "perspective":
        t = math.tan(math.radians(camera.fov_y) / 2.0)
        d = np.stack([SX * t * aspect, SY * t, -np.ones_like(SX)], axis=-1)
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        return np.zeros_like(d), d
    half = camera.height / 2.0
    o = np.stack([SX * half * aspect, SY * half, np.zeros_like(SX)], axis=-1)
    return o, np.broadcast_to([0.0, 0.0, -1.0], o.shape).copy()


def viewer(camera) -> str:
    """The oracle's eye vector: a local viewer for perspective, the viewer at
    infinity (E = (0, 0, 1)) for orthographic cameras."""
    return "infinite" if camera.projection == "orthographic" else "local"


def light_to_eye(light, camera):
    """The light with its position (and spot direction) in eye space."""
    R, eye = view_basis(camera)
    pos = np.asarray(light.position, dtype=np.float64)
    xyz = R @ (pos[:3] - eye * pos[3])
    changes = {"position": (*xyz.tolist(), pos[3])}
    if isinstance(light, clshade.SpotLight):
        changes["direction"] = tuple((R @ np.asarray(light.direction)).tolist())
    return dataclasses.replace(light, **changes)


# -- shapes ---------------------------------------------------------------------

def _affine(linear, centre):
    m = np.eye(4)
    m[:3, :3] = linear
    m[:3, 3] = centre
    return m


def uv_sphere(n_lon: int, n_lat: int) -> clshade.Mesh:
    """Unit UV sphere: n_lon segments round the z axis, n_lat from pole to
    pole, a closed consistently oriented mesh (poles and seam shared), exact
    vertex normals (the vertices themselves)."""
    theta = np.pi * np.arange(1, n_lat) / n_lat               # ring colatitudes
    phi = 2 * np.pi * np.arange(n_lon) / n_lon
    T, P = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(T) * np.cos(P), np.sin(T) * np.sin(P), np.cos(T)], -1).reshape(-1, 3)
    verts = np.vstack([[0, 0, 1.0], ring, [0, 0, -1.0]])
    north, south = 0, len(verts) - 1

    def at(i, j):                  # ring i (0 .. n_lat - 2), longitude j
        return 1 + i * n_lon + j % n_lon
    faces = [[north, at(0, j), at(0, j + 1)] for j in range(n_lon)]
    for i in range(n_lat - 2):
        for j in range(n_lon):
            faces += [[at(i, j), at(i + 1, j), at(i + 1, j + 1)], [at(i, j), at(i + 1, j + 1), at(i, j + 1)]]
    faces += [[south, at(n_lat - 2, j + 1), at(n_lat - 2, j)] for j in range(n_lon)]
    return clshade.Mesh(verts, np.asarray(faces), vertex_normals=verts)


@dataclasses.dataclass
class Ellipsoid:
    """x = centre + axes @ diag(radii) u for unit u; a sphere when the radii are equal.

    axes: (3, 3) rotation (columns are the principal axes).  Tessellated as
    uv_sphere(n_lon, n_lat) under the model matrix (a non-uniform scaling
    for unequal radii: the library must move its normals by the inverse
    transpose)."""
    centre: tuple
    radii: tuple
    axes: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    n_lon: int = 96
    n_lat: int = 48

    @property
    def A(self):
        return np.asarray(self.axes, dtype=np.float64) @ np.diag(self.radii)

    def mesh(self):
        return uv_sphere(self.n_lon, self.n_lat), _affine(self.A, self.centre)

    def chord_error(self) -> float:
        """Largest gap, in unit-sphere space, between the unit sphere and a
        face of the tessellation: 1 - (smallest distance of a face's plane
        from the centre).  About 1 - cos(g), g the angular circumradius of a
        quad, below (pi / n)^2 / 2 with n = min(n_lon / 2, n_lat)."""
        mesh = uv_sphere(self.n_lon, self.n_lat)
        v = mesh.vertices[mesh.faces]
        n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
        d = np.abs(np.sum(n * v[:, 0], axis=1)) / np.linalg.norm(n, axis=1)
        return float(1.0 - d.min())

    def hit(self, o, d):
        """Ray parameter t (inf for a miss), unnormalised outward normal and
        part (always 0: one smooth surface) of the first hit, for world rays
        o + t d ((N, 3) each).  The normal is
        the gradient of |A^-1 (x - c)|^2, A^-T A^-1 (x - c)."""
        Ai = np.linalg.inv(self.A)
        uo = (o - np.asarray(self.centre)) @ Ai.T
        ud = d @ Ai.T
        a = np.sum(ud * ud, axis=1)
        b = np.sum(uo * ud, axis=1)
        c = np.sum(uo * uo, axis=1) - 1.0
        disc = b * b - a * c
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(disc)) / a
        t = np.where((disc >= 0) & (t > 0), t, np.inf)
        u = uo + np.where(np.isfinite(t), t, 0)[:, None] * ud
        return t, u @ Ai, np.zeros(len(t), int)      # (A^-T u) as rows: u @ A^-1

    def surface_scale(self):
        """(smallest radius, condition number of A): a world step e moves the
        unit-sphere point by at most e / smallest radius, and the normal's
        angle by at most cond(A) times the unit sphere's."""
        r = np.asarray(self.radii, dtype=np.float64)
        return float(r.min()), float(r.max() / r.min())


@dataclasses.dataclass
class Rectangle:
    """The flat rectangle centre + a u + b v, |a|, |b| <= 1 (u, v orthogonal
    half-edge vectors); tessellated as an n x n grid, which is exact."""
    centre: tuple
    u: tuple
    v: tuple
    n: int = 4

    def mesh(self):
        g = np.linspace(-1.0, 1.0, self.n + 1)
        X, Y = np.meshgrid(g, g, indexing="ij")
        verts = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], -1)
        k = self.n + 1
        faces = []
        for i in range(self.n):
            for j in range(self.n):
                a, b, c, e = i * k + j, (i + 1) * k + j, (i + 1) * k + j + 1, i * k + j + 1
                faces += [[a, b, c], [a, c, e]]
        u, v = np.asarray(self.u, float), np.asarray(self.v, float)
        n = np.cross(u, v)
        return clshade.Mesh(verts, np.asarray(faces)), _affine(np.column_stack([u, v, n / np.linalg.norm(n)]),
                                                                self.centre)

    def chord_error(self) -> float:
        return 0.0

    def hit(self, o, d):
        u, v, c = (np.asarray(x, dtype=np.float64) for x in (self.u, self.v, self.centre))
        n = np.cross(u, v)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((c - o) @ n) / (d @ n)
        p = o + np.where(np.isfinite(t), t, 0)[:, None] * d
        a = (p - c) @ u / (u @ u)
        b = (p - c) @ v / (v @ v)
        inside = np.isfinite(t) & (t > 0) & (np.abs(a) <= 1) & (np.abs(b) <= 1)
        return np.where(inside, t, np.inf), np.broadcast_to(n, p.shape), np.zeros(len(t), int)

    def surface_scale(self):
        return np.inf, 1.0


@dataclasses.dataclass
class Box:
    """x = centre + axes @ diag(half) @ twist u for u in [-1, 1]^3: a box,
    or with a twist (a rotation applied before the scaling) a parallelepiped
    whose face normals a model-view matrix would tilt; each face two
    triangles (exact), for flat shading."""
    centre: tuple
    half: tuple
    axes: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    twist: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))

    @property
    def A(self):
        return np.asarray(self.axes, dtype=np.float64) @ np.diag(self.half) @ np.asarray(self.twist)

    def mesh(self):
        verts, faces = [], []
        for axis in range(3):
            for sign in (-1.0, 1.0):
                a, b = (axis + 1) % 3, (axis + 2) % 3
                quad = []
                for sa, sb in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                    p = np.zeros(3)
                    p[axis], p[a], p[b] = sign, sa * sign, sb
                    quad.append(p)
                k = len(verts)
                verts += quad
                faces += [[k, k + 1, k + 2], [k, k + 2, k + 3]]
        return clshade.Mesh(np.asarray(verts), np.asarray(faces)), _affine(self.A, self.centre)

    def chord_error(self) -> float:
        return 0.0

    def hit(self, o, d):
        Ai = np.linalg.inv(self.A)
        uo = (o - np.asarray(self.centre)) @ Ai.T
        ud = d @ Ai.T
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (-1.0 - uo) / ud, (1.0 - uo) / ud
        lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
        lo = np.where(ud == 0, np.where(np.abs(uo) <= 1, -np.inf, np.inf), lo)
        hi = np.where(ud == 0, np.where(np.abs(uo) <= 1, np.inf, -np.inf), hi)
        t_in, t_out = lo.max(axis=1), hi.min(axis=1)
        axis = lo.argmax(axis=1)
        ok = (t_in <= t_out) & (t_in > 0)
        normal_u = np.zeros_like(uo)
        rows = np.arange(len(uo))
        normal_u[rows, axis] = -np.sign(ud[rows, axis])     # the face entered faces the ray
        part = 2 * axis + (normal_u[rows, axis] > 0)         # which of the six faces
        return np.where(ok, t_in, np.inf), normal_u @ Ai, part   # gradient of u_axis: A^-T e_axis

    def surface_scale(self):
        return np.inf, 1.0


# -- the oracle -------------------------------------------------------------------

@dataclasses.dataclass
class Cast:
    """What every pixel's ray hits first.

    index: (H, W) int, the shape (= scene object) hit, -1 for none;
    part: (H, W) int, which flat face of that shape (box faces), else 0;
    t: (H, W) float64 distance along the unit ray (inf for none);
    position, normal: (H, W, 3) float64 eye-space hit point and unit outward
    normal (zero where nothing is hit); cos_incidence: (H, W) |ray . normal|."""
    index: np.ndarray
    part: np.ndarray
    t: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    cos_incidence: np.ndarray

    @property
    def covered(self):
        return self.index >= 0

    def silhouette(self):
        """(H, W) bool: pixels within one pixel of a silhouette: their 3x3
        neighbourhood (clamped at the image border) holds more than one
        shape index (background, -1, counts as one)."""
        idx = np.pad(self.index, 1, mode="edge")
        h, w = self.index.shape
        lo, hi = self.index.copy(), self.index.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                lo = np.minimum(lo, idx[1 + dy:1 + dy + h, 1 + dx:1 + dx + w])
                hi = np.maximum(hi, idx[1 + dy:1 + dy + h, 1 + dx:1 + dx + w])
        return lo != hi

    def interior(self, parts=True):
        """(H, W) bool: covered pixels whose 3x3 neighbourhood (clamped at the
        image border) all hits the same shape (and, with parts, the same face
        of it): away from every silhouette and edge."""
        key = self.index * 8 + (self.part if parts else 0)
        idx = np.pad(key, 1, mode="edge")
        h, w = self.index.shape
        same = np.ones((h, w), bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                same &= idx[1 + dy:1 + dy + h, 1 + dx:1 + dx + w] == key
        return same & self.covered


def cast(shapes, camera, width, height) -> Cast:
    """Cast the pixel rays (pixel_rays) into the world and keep, per pixel,
    the nearest hit between the near and far planes."""
    R, eye = view_basis(camera)
    o_eye, d_eye = (a.reshape(-1, 3) for a in pixel_rays(camera, width, height))
    o, d = o_eye @ R + eye, d_eye @ R                # world rays (R is orthonormal)
    best = np.full(len(o), np.inf)
    index = np.full(len(o), -1)
    part = np.zeros(len(o), int)
    normal = np.zeros((len(o), 3))
    for k, shape in enumerate(shapes):
        t, n, pt = shape.hit(o, d)
        with np.errstate(invalid="ignore"):
            z = -(o_eye[:, 2] + t * d_eye[:, 2])           # eye distance along -z (d_z < 0)
            t = np.where((z >= camera.near) & (z <= camera.far), t, np.inf)
        nearer = t < best
        best = np.where(nearer, t, best)
        index = np.where(nearer, k, index)
        part = np.where(nearer, pt, part)
        normal = np.where(nearer[:, None], n, normal)
    hit = index >= 0
    n_eye = normal @ R.T
    n_eye[hit] /= np.linalg.norm(n_eye[hit], axis=1, keepdims=True)
    p_eye = np.where(hit[:, None], o_eye + np.where(hit, best, 0)[:, None] * d_eye, 0.0)
    cos_inc = np.abs(np.sum(n_eye * d_eye, axis=1))
    shape2 = (height, width)
    return Cast(index.reshape(shape2), part.reshape(shape2), best.reshape(shape2), p_eye.reshape(height, width, 3),
                n_eye.reshape(height, width, 3), cos_inc.reshape(shape2))


def shade(c: Cast, materials, lights, camera, *, specular="blinn", toon=None, background=(0, 0, 0, 1)):
    """(H, W, 4) float64: every hit point lit by the float64 lighting oracle
    with the true normal (lights in world space), the background elsewhere."""
    eye_lights = [light_to_eye(light, camera) for light in lights]
    out = np.empty(c.index.shape + (4,))
    out[:] = background
    for k, material in enumerate(materials):
        sel = c.index == k
        if sel.any():
            out[sel] = reference.shade_points(c.position[sel], c.normal[sel], material, eye_lights,
                                              specular=specular, toon=toon, viewer=viewer(camera))
    return out


def scene_of(shapes, materials, lights, camera, background=(0, 0, 0, 1)) -> clshade.Scene:
    """The clshade scene of the shapes' tessellations, one object per shape (same order)."""
    objects = []
    for shape, material in zip(shapes, materials):
        mesh, model = shape.mesh()
        objects.append(clshade.Object(mesh, material, model))
    return clshade.Scene(objects, lights, camera, background)


# -- error bounds ------------------------------------------------------------------

#: Snapping moves each vertex by at most 1/512 pixel per axis (round to 1/256):
#: the surface the pixel centre samples moves by at most that much on screen,
#: i.e. (1/512) sqrt(2) pixel sideways; along the ray that is that over the
#: tangent of the incidence angle, bounded below by dividing by cos(incidence).
SNAP_PIXELS = math.sqrt(2.0) / 512.0


def position_bound(c: Cast, shapes, camera, height):
    """(H, W) float64 bound on |G-buffer position - true hit point| at covered
    interior pixels.

    Two sources, both measured along the ray, hence over cos(incidence):
    the tessellation lies inside the surface by at most chord_error in
    unit-shape space, at most chord_error * (largest radius) in the world
    (a first-order bound on the gap along the ray: doubled, which covers the
    curvature term for the incidence angles the tests keep, cos >= 0.35);
    snapping shifts the triangle by SNAP_PIXELS on screen."""
    bound = np.zeros(c.index.shape)
    depth = np.maximum(-c.position[..., 2], 0.0)
    px = pixel_size(camera, height, depth)
    cos = np.maximum(c.cos_incidence, 1e-3)
    for k, shape in enumerate(shapes):
        sel = c.index == k
        radius = max(getattr(shape, "radii", (0.0,)))
        gap = 2.0 * shape.chord_error() * radius
        bound[sel] = (gap + SNAP_PIXELS * px[sel]) / cos[sel]
    # plus float64 rounding of the rasterizer's arithmetic, relative to the depth
    return bound + 1e-9 * (1.0 + depth)


def normal_bound(c: Cast, shapes, position_error):
    """(H, W) bound, in radians, on the angle between the G-buffer's normal
    (interpolated from exact vertex normals) and the true normal.

    Flat shapes: 0 (their normal is constant).  Ellipsoids: on the unit
    sphere the interpolated normal is the direction of the interpolated
    point u_mesh (normals are the points there, and interpolation is
    linear), so its angle to the true u is at most arcsin(|u_mesh - u| /
    |u_mesh|) <= (pi / 2) |u_mesh - u| / (1 - chord), with |u_mesh - u| <=
    position_error / r_min; the world normal A^-T u turns by at most cond(A)
    times that angle (to first order in the angle)."""
    bound = np.zeros(c.index.shape)
    for k, shape in enumerate(shapes):
        sel = c.index == k
        r_min, cond = shape.surface_scale()
        if np.isfinite(r_min):
            bound[sel] = cond * (math.pi / 2) * position_error[sel] / (r_min * (1.0 - shape.chord_error()))
    return bound


def colour_bound(c: Cast, materials, lights, camera, position_error, normal_error, *, specular="blinn"):
    """(H, W) float64 bound on the colour change (every channel) when the
    hit point moves by position_error and its normal turns by normal_error.

    Angles between unit vectors bound their differences.  Per light: the
    direction to a point light turns by dL <= arcsin(dp / d) <= (pi / 2) dp
    / d (0 for a directional light), to a local viewer by dE <= (pi / 2) dp
    / |p| (0 at infinity); H = (L + E) / |L + E| by dH <= (pi / 2) (dL +
    dE) / |L + E|; R = 2 (L.N) N - L by dR <= 2 (dL + dN) + 2 dN + dL.  The
    diffuse term kd Id max(L.N, 0) changes by at most kd Id (dN + dL), the
    specular ks Is x^beta (beta >= 1) by at most ks Is beta dx, with dx <=
    dN + dH (Blinn) or dR + dE (Phong); the attenuation 1 / (kc + kl d +
    kq d^2) by at most (kl + 2 kq (d + dp)) dp / denom(d - dp)^2.  Spot
    lights are not covered (the tests use none)."""
    bound = np.zeros(c.index.shape)
    eye_lights = [light_to_eye(light, camera) for light in lights]
    p, n = c.position, c.normal
    dp, dN = position_error, normal_error
    dist_eye = np.maximum(np.linalg.norm(p, axis=-1), 1e-9)
    dE = np.zeros_like(dp) if viewer(camera) == "infinite" else (math.pi / 2) * dp / dist_eye
    E = np.broadcast_to([0, 0, 1.0], p.shape) if viewer(camera) == "infinite" else -p / dist_eye[..., None]
    for k, material in enumerate(materials):
        sel = c.index == k
        kd, ks = np.max(material.diffuse[:3]), np.max(material.specular[:3])
        beta = material.shininess
        assert beta == 0 or beta >= 1, "x^beta is not Lipschitz at 0 for beta < 1"
        total = np.zeros(sel.sum())
        for light in eye_lights:
            assert not isinstance(light, clshade.SpotLight)
            pos = np.asarray(light.position)
            if pos[3] == 0:
                L = np.broadcast_to(pos[:3] / np.linalg.norm(pos[:3]), (sel.sum(), 3))
                dL = np.zeros(sel.sum())
                att, datt = 1.0, 0.0
            else:
                to = pos[:3] - p[sel]
                dist = np.linalg.norm(to, axis=1)
                L = to / dist[:, None]
                dL = (math.pi / 2) * dp[sel] / dist
                kc, kl, kq = light.attenuation
                near = np.maximum(dist - dp[sel], 0.0)
                att = 1.0 / (kc + kl * dist + kq * dist * dist)
                datt = (kl + 2 * kq * (dist + dp[sel])) * dp[sel] / (kc + kl * near + kq * near * near) ** 2
            Id, Is = np.max(light.diffuse[:3]), np.max(light.specular[:3])
            diffuse = kd * Id * (dN[sel] + dL)
            if specular == "blinn":
                half = np.linalg.norm(L + E[sel], axis=1)
                dx = dN[sel] + (math.pi / 2) * (dL + dE[sel]) / np.maximum(half, 1e-9)
            else:
                dx = 4 * dN[sel] + 3 * dL + dE[sel]
            spec = ks * Is * max(beta, 1.0) * dx
            # value bounds times the attenuation's change: diffuse <= kd Id, specular <= ks Is
            total += att * (diffuse + spec) + datt * (kd * Id + ks * Is)
        bound[sel] = total
    return bound


def gbuffer_problems(gb, c: Cast, shapes, camera, min_cos=0.35) -> list:
    """What is wrong with a G-buffer (float64 planes) of the shapes' scene
    against the ray cast c: objects seen away from a silhouette, positions
    outside position_bound at interior pixels.  [] when nothing is."""
    problems = []
    height = c.index.shape[0]
    wrong = (gb.material_id != c.index) & ~c.silhouette()
    if wrong.any():
        problems.append(f"{wrong.sum()} pixels show the wrong object away from a silhouette")
    inside = c.interior() & (c.cos_incidence >= min_cos)
    bound = position_bound(c, shapes, camera, height)
    err = np.linalg.norm(gb.position - c.position, axis=-1)
    if np.any(err[inside] > bound[inside]):
        problems.append(f"positions off by up to {np.max(err[inside] / bound[inside]):.3g} times their bound")
    return problems
