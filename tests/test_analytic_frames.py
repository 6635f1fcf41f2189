"""Frames against the analytic oracle (tests/analytic.py): closed-form ray
casting of a plane, spheres, ellipsoids under non-uniform scaling and boxes,
for perspective and orthographic cameras, every rasterizer backend
(conftest.RASTERIZERS) and all four shading modes.

What is compared, and the tolerance of each (derived in analytic.py):
- coverage and depth order: the object seen at each pixel equals the ray
  cast's first hit, except within one pixel of an analytic silhouette (the
  tessellations' chord error is under a tenth of a pixel here: see
  test_tessellation_is_fine_enough);
- G-buffer position and normal at interior pixels: within position_bound
  (chord error and 1/256-pixel snapping, along the ray) and normal_bound;
- colour at interior pixels: within colour_bound (the lighting's change for
  those position and normal errors) plus the float32 tolerance.
Interior: the pixel's 3x3 neighbourhood hits one face of one shape, and the
ray meets the surface at cos(incidence) >= 0.35 (grazing pixels amplify the
tessellation error without bound).
"""
import math

import numpy as np
import pytest

import clshade

import analytic as A
from conftest import FLOAT_TOL, renderer_for

W, H = 96, 72
MIN_COS = 0.35


def _rot(angle_deg, axis):
    """(3, 3) rotation (Rodrigues), written here so the oracle owns its matrices."""
    a = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    t = math.radians(angle_deg)
    return np.eye(3) + math.sin(t) * k + (1 - math.cos(t)) * (k @ k)


CAMERAS = {
    "perspective": clshade.Camera.look_at((0.3, 0.5, 5), (0, 0, 0), (0, 1, 0), fov_y=40),
    "orthographic": clshade.Camera.orthographic((0.3, 0.5, 5), (0, 0, 0), (0, 1, 0), height=3.6),
}

# a tilted wall behind a sphere and an ellipsoid (radii 0.7, 0.35, 0.5,
# rotated), and a small sphere half sunk into the wall (which surface is in
# front changes along their intersection curve)
SHAPES = [A.Rectangle((0, 0, -1.5), (2.6, 0, 0), (0, 1.8, 0.4)),
          A.Ellipsoid((-0.6, 0.1, 0.3), (0.8, 0.8, 0.8)),
          A.Ellipsoid((0.9, -0.2, 0.2), (0.7, 0.35, 0.5), _rot(35, (1, 2, 0.5))),
          A.Ellipsoid((0.3, 1.05, -1.5), (0.45, 0.45, 0.45))]
MATERIALS = [clshade.Material(ambient=(0.2,) * 3, diffuse=(0.6, 0.6, 0.5), specular=(0.3,) * 3, shininess=10),
             clshade.Material(ambient=(0.1,) * 3, diffuse=(0.8, 0.3, 0.2), specular=(0.6,) * 3, shininess=20),
             clshade.Material(ambient=(0.1,) * 3, diffuse=(0.2, 0.5, 0.8, 0.7), specular=(0.5,) * 3, shininess=15),
             clshade.Material(ambient=(0.1,) * 3, diffuse=(0.7, 0.7, 0.2), specular=(0.4,) * 3, shininess=8)]
LIGHTS = [clshade.PointLight((3, 4, 5), ambient=(0.1,) * 3, diffuse=(0.7,) * 3, attenuation=(1, 0.02, 0.005)),
          clshade.PointLight((-1, 0.5, 1, 0), ambient=(0,) * 3, diffuse=(0.3,) * 3, specular=(0.4,) * 3)]
BACKGROUND = (0.1, 0.2, 0.3, 0.25)


@pytest.fixture(scope="module", params=list(CAMERAS))
def setup(request):
    """(camera, the oracle's Cast, the clshade scene) for each camera."""
    camera = CAMERAS[request.param]
    return camera, A.cast(SHAPES, camera, W, H), A.scene_of(SHAPES, MATERIALS, LIGHTS, camera, BACKGROUND)


def test_tessellation_is_fine_enough(setup):
    # The one-pixel silhouette band is enough when the tessellation's chord
    # error (largest radius times the unit-sphere gap) is well under a pixel:
    # r (1 - cos g) with g about half a quad's angular diagonal, sqrt((2 pi /
    # 96)^2 + (pi / 48)^2) / 2 = 0.046: about 1e-3 r.
    camera, c, _ = setup
    for shape in SHAPES[1:]:
        g = math.hypot(2 * math.pi / shape.n_lon, math.pi / shape.n_lat) / 2
        assert shape.chord_error() <= 1 - math.cos(g)
        px = A.pixel_size(camera, H, 4.0)         # the nearest object is 4 away
        assert shape.chord_error() * max(shape.radii) < 0.1 * px


def test_coverage_and_depth_order(setup, rasterizer):
    camera, c, scene = setup
    gb = renderer_for(rasterizer).render(scene, W, H, precision="double").gbuffer
    # the scene does test depth order along a surface intersection: the wall
    # hides part of the sunk sphere's silhouette, which shows elsewhere
    alone = A.cast(SHAPES[3:], camera, W, H).covered
    assert np.sum(alone & (c.index == 3)) > 50 and np.sum(alone & (c.index == 0)) > 20
    # every object is seen, and which object a pixel shows (-1 for none)
    # matches the first analytic hit away from silhouettes
    assert set(np.unique(c.index)) == {-1, 0, 1, 2, 3}
    wrong = gb.material_id != c.index
    band = c.silhouette()
    assert not np.any(wrong & ~band), f"{np.sum(wrong & ~band)} pixels wrong away from a silhouette"
    # and within the band, only a few: the tessellation is under a tenth of a pixel inside the surface
    assert np.sum(wrong) <= 0.05 * np.sum(band)


def _interior(c):
    return c.interior() & (c.cos_incidence >= MIN_COS)


def test_positions_and_normals(setup, rasterizer):
    camera, c, scene = setup
    gb = renderer_for(rasterizer).render(scene, W, H, precision="double").gbuffer
    inside = _interior(c)
    assert inside.sum() > 0.5 * W * H
    bound = A.position_bound(c, SHAPES, camera, H)
    err = np.linalg.norm(gb.position - c.position, axis=-1)
    assert np.all(err[inside] <= bound[inside]), f"position off by {np.max(err[inside] / bound[inside]):.3g} bounds"
    n = gb.normal[inside]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    angle = np.arccos(np.clip(np.sum(n * c.normal[inside], axis=1), -1, 1))
    # arccos near 1 loses half the digits: 1e-7 rad covers float64 rounding
    assert np.all(angle <= A.normal_bound(c, SHAPES, bound)[inside] + 1e-7)
    # window depth grows with eye distance: the nearer of any two pixels has the smaller depth
    d_eye = -c.position[inside][:, 2]
    order = np.argsort(d_eye)
    gap = np.diff(d_eye[order]) > 2 * bound[inside][order][1:] + 2 * bound[inside][order][:-1]
    assert np.all(np.diff(gb.depth[inside][order].astype(np.float64))[gap] >= 0)


def _colour_check(frame, c, camera, lights, materials, specular="blinn", toon=None, skip=None):
    bound = A.position_bound(c, SHAPES, camera, H)
    nb = A.normal_bound(c, SHAPES, bound)
    tol = A.colour_bound(c, materials, lights, camera, bound, nb, specular=specular)
    want = A.shade(c, materials, lights, camera, specular=specular, toon=toon, background=BACKGROUND)
    inside = _interior(c) & (True if skip is None else ~skip)
    diff = np.abs(frame.color - want).max(axis=-1)
    scale = np.maximum(1.0, np.abs(want).max(axis=-1))
    assert np.all(diff[inside] <= tol[inside] + FLOAT_TOL * scale[inside]), \
        f"colour off by up to {np.max(diff[inside]):.3g} at bound {tol[inside][np.argmax(diff[inside])]:.3g}"
    # alpha is exact: the material's diffuse alpha where covered, the background's elsewhere
    cov = frame.gbuffer.covered
    np.testing.assert_array_equal(frame.color[~cov], np.asarray(BACKGROUND, frame.color.dtype)[None].repeat((~cov).sum(), 0))
    alpha = np.array([m.diffuse[3] for m in materials])[frame.gbuffer.material_id[cov]]
    np.testing.assert_array_equal(frame.color[cov][:, 3], alpha.astype(frame.color.dtype))
    return inside


@pytest.mark.parametrize("specular", ["blinn", "phong"])
@pytest.mark.parametrize("precision", ["float", "double"])
def test_phong_colour(setup, rasterizer, specular, precision):
    camera, c, scene = setup
    frame = renderer_for(rasterizer).render(scene, W, H, shading="phong", specular=specular, precision=precision)
    _colour_check(frame, c, camera, LIGHTS, MATERIALS, specular)


def _near_band_edge(c, camera, lights, bands, normal_bound, position_bound):
    """(H, W) bool: pixels whose L.N for some light could lie on either side
    of a band edge, given the normal and light-direction errors."""
    near = np.zeros(c.index.shape, bool)
    for light in lights:
        pos = np.asarray(A.light_to_eye(light, camera).position)
        to = pos[:3] - c.position * pos[3]
        dist = np.linalg.norm(to, axis=-1, keepdims=True)
        ldotn = np.sum(to / dist * c.normal, axis=-1)
        # L.N moves by at most dN + dL (dL as in analytic.colour_bound), plus float32 rounding
        slack = normal_bound + ((math.pi / 2) * position_bound / dist[..., 0] if pos[3] else 0) + 1e-6
        for edge in bands:
            near |= np.abs(ldotn - edge) <= slack
    return near


@pytest.mark.parametrize("bands", [True, (0.9, 0.6, 0.3, 0.1)], ids=["lecture", "custom"])
@pytest.mark.parametrize("precision", ["float", "double"])
def test_toon_colour(setup, rasterizer, bands, precision):
    camera, c, scene = setup
    frame = renderer_for(rasterizer).render(scene, W, H, shading="toon", toon=bands, precision=precision)
    edges = (0.75, 0.5, 0.25, 0.0) if bands is True else bands
    pb = A.position_bound(c, SHAPES, camera, H)
    near = _near_band_edge(c, camera, LIGHTS, edges, A.normal_bound(c, SHAPES, pb), pb)
    inside = _colour_check(frame, c, camera, LIGHTS, MATERIALS, toon=bands, skip=near)
    assert inside.sum() > 0.4 * W * H


# Gouraud: matte spheres under directional lights, where the lighting
# kd Id (N.L) + ka Ia is linear in the unit-sphere point (N = u), so
# interpolating exact vertex colours gives kd Id (u_mesh . L) + ka Ia: off by
# at most kd Id |u_mesh - u| <= kd Id dp / r from the true colour, wherever
# all three corners are lit (L.N above the quad's angular diagonal; the
# clamp at the terminator is not linear).
GOURAUD_SHAPES = [A.Rectangle((0, 0, -1.5), (2.6, 0, 0), (0, 1.8, 0.4)),
                  A.Ellipsoid((-0.6, 0.1, 0.3), (0.8, 0.8, 0.8)),
                  A.Ellipsoid((0.9, -0.2, 0.2), (0.6, 0.6, 0.6))]
MATTE = [clshade.Material(ambient=(0.2,) * 3, diffuse=d, specular=(0, 0, 0)) for d in
         ((0.6, 0.6, 0.5), (0.8, 0.3, 0.2), (0.2, 0.5, 0.8))]
DIRECTIONAL = [clshade.PointLight((1, 2, 3, 0), ambient=(0.2,) * 3, diffuse=(0.7,) * 3),
               clshade.PointLight((-2, 0.5, 1, 0), ambient=(0,) * 3, diffuse=(0.3,) * 3)]


@pytest.mark.parametrize("camera", list(CAMERAS))
@pytest.mark.parametrize("precision", ["float", "double"])
def test_gouraud_colour(rasterizer, camera, precision):
    cam = CAMERAS[camera]
    c = A.cast(GOURAUD_SHAPES, cam, W, H)
    scene = A.scene_of(GOURAUD_SHAPES, MATTE, DIRECTIONAL, cam, BACKGROUND)
    frame = renderer_for(rasterizer).render(scene, W, H, shading="gouraud", precision=precision)
    want = A.shade(c, MATTE, DIRECTIONAL, cam, background=BACKGROUND)
    pb = A.position_bound(c, GOURAUD_SHAPES, cam, H)
    tol = np.zeros((H, W))
    lit = np.ones((H, W), bool)
    for k, shape in enumerate(GOURAUD_SHAPES):
        sel = c.index == k
        if isinstance(shape, A.Ellipsoid):
            r = shape.radii[0]
            # kd Id |u_mesh - u| summed over the lights, |u_mesh - u| <= dp / r
            tol[sel] = max(MATTE[k].diffuse[:3]) * sum(max(lt.diffuse[:3]) for lt in DIRECTIONAL) * pb[sel] / r
            diagonal = math.hypot(2 * math.pi / shape.n_lon, math.pi / shape.n_lat)
            for light in DIRECTIONAL:
                d = np.asarray(A.light_to_eye(light, cam).position[:3])
                ldotn = c.normal[sel] @ (d / np.linalg.norm(d))
                lit[sel] &= (ldotn > diagonal) | (ldotn < -diagonal)
    inside = _interior(c) & lit
    assert inside.sum() > 0.4 * W * H
    diff = np.abs(frame.color - want).max(axis=-1)
    assert np.all(diff[inside] <= tol[inside] + FLOAT_TOL), f"off by up to {diff[inside].max():.3g}"


# Flat: boxes (each face exactly two triangles) under non-uniform scaling,
# lit by directional lights.  Every point of a face then has the same L and
# N; matte, the colour is constant per face under any camera; with a
# specular term it is constant too under the orthographic camera, whose
# viewer is at infinity (E = (0, 0, 1) everywhere).  So the face colour the
# library lights at a triangle's centroid is the colour the oracle lights at
# the hit point, exactly: float32 tolerance only.
# The second is a parallelepiped (scaled after a rotation): a model-view
# matrix would tilt its face normals, the inverse transpose does not.
BOXES = [A.Rectangle((0, 0, -1.5), (2.6, 0, 0), (0, 1.8, 0.4)),
         A.Box((-0.7, 0, 0.2), (0.5, 0.3, 0.6), _rot(30, (1, 1, 0))),
         A.Box((0.8, -0.1, 0.0), (0.3, 0.6, 0.25), _rot(-50, (0.2, 1, 0.4)), _rot(40, (1, 0.3, 0.2)))]
SHINY = [clshade.Material(ambient=(0.2,) * 3, diffuse=(0.6, 0.6, 0.5), specular=(0.5,) * 3, shininess=4),
         clshade.Material(ambient=(0.1,) * 3, diffuse=(0.8, 0.3, 0.2), specular=(0.6,) * 3, shininess=3),
         clshade.Material(ambient=(0.1,) * 3, diffuse=(0.2, 0.5, 0.8), specular=(0.5,) * 3, shininess=2)]


@pytest.mark.parametrize("camera", list(CAMERAS))
@pytest.mark.parametrize("precision", ["float", "double"])
def test_flat_colour(rasterizer, camera, precision):
    cam = CAMERAS[camera]
    materials = SHINY if camera == "orthographic" else MATTE
    c = A.cast(BOXES, cam, W, H)
    scene = A.scene_of(BOXES, materials, DIRECTIONAL, cam, BACKGROUND)
    frame = renderer_for(rasterizer).render(scene, W, H, shading="flat", precision=precision)
    want = A.shade(c, materials, DIRECTIONAL, cam, background=BACKGROUND)
    inside = c.interior()
    assert inside.sum() > 0.5 * W * H and len(np.unique((c.index * 8 + c.part)[inside])) >= 5   # four box faces and the wall
    wrong = frame.gbuffer.material_id != c.index
    assert not np.any(wrong & ~c.silhouette())
    diff = np.abs(frame.color - want).max(axis=-1)
    tol = 1e-12 if precision == "double" else FLOAT_TOL
    assert np.all(diff[inside] <= tol), f"off by up to {diff[inside].max():.3g}"


def test_orthographic_specular_uses_the_viewer_at_infinity(rasterizer):
    # A flat wall facing the camera squarely, a directional light: with E =
    # (0, 0, 1) every pixel has the same N.H, so the highlight is uniform;
    # a viewer at the origin (E = -p / |p|) would make it peak at the centre.
    cam = CAMERAS["orthographic"]
    R, _ = A.view_basis(cam)
    wall = A.Rectangle(tuple(-2 * R[2]), tuple(3 * R[0]), tuple(3 * R[1]))     # normal R[2]: towards the eye
    m = clshade.Material(ambient=(0, 0, 0), diffuse=(0, 0, 0), specular=(1, 1, 1), shininess=50)
    tilt = R.T @ np.array([math.sin(math.radians(20)), 0, math.cos(math.radians(20))])
    light = clshade.PointLight((*tilt, 0), ambient=(0, 0, 0))
    frame = renderer_for(rasterizer).render(A.scene_of([wall], [m], [light], cam), 64, 48)
    assert frame.gbuffer.covered.all()
    # by hand: L at 20 degrees from N = E, so N.H = cos 10 degrees
    np.testing.assert_allclose(frame.color[..., :3], math.cos(math.radians(10)) ** 50, atol=FLOAT_TOL)


def test_a_floor_cut_by_the_near_plane(rasterizer):
    # A 40 x 40 floor one unit below a camera that stands on it: its
    # triangles reach behind the camera and are clipped at the near plane,
    # and the clipped pieces' barycentrics must still refer to the original
    # faces: every covered pixel's position is the ray's hit on the floor,
    # and coverage is exactly the rays that hit it (between near and far).
    cam = clshade.Camera.look_at((0, 0, 0), (0, -0.3, -1), (0, 1, 0), fov_y=60, near=0.1, far=100)
    floor = [A.Rectangle((0, -1, 0), (20, 0, 0), (0, 0, -20), n=2)]
    c = A.cast(floor, cam, W, H)
    m = [clshade.Material(specular=(0, 0, 0))]
    gb = renderer_for(rasterizer).render(A.scene_of(floor, m, [clshade.PointLight((0, 3, 0))], cam), W, H,
                                         precision="double").gbuffer
    assert c.covered.any() and not c.covered.all()
    assert not np.any((gb.covered != c.covered) & ~c.silhouette())
    inside = c.interior()
    bound = A.position_bound(c, floor, cam, H)
    err = np.linalg.norm(gb.position - c.position, axis=-1)
    assert np.all(err[inside] <= bound[inside]), f"off by {np.max(err[inside] / bound[inside]):.3g} bounds"
