"""Hard cases: the numerical contract, on the float, fast (-cl-fast-relaxed-math)
and double builds, against the float64 reference and the agreed answers.

Tolerances: float 1e-5, fast 5e-5, double 1e-9, relative to max(1, |value|)
(the d -> 0 case is a million)."""
import math

import numpy as np
import pytest

import clshade
from clshade import reference, shapes
from clshade.geometry import eye_space_geometry
from clshade.hardcases import CASES
from clshade.normals import newell_face_normals
from clshade.transforms import rotation, scaling, translation

from conftest import DOUBLE_TOL, FAST_TOL, FLOAT_TOL, simple_scene

TOL = {"float": FLOAT_TOL, "fast": FAST_TOL, "double": DOUBLE_TOL}
BUILDS = ["float", "fast", "double"]


@pytest.mark.parametrize("precision", BUILDS)
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_point_case(renderer, case, precision):
    p, n = case.arrays()
    got = renderer.shade_points(p, n, case.material, case.lights, specular=case.specular, precision=precision)
    want = reference.shade_points(p, n, case.material, case.lights, specular=case.specular)
    assert np.all(np.isfinite(got)), f"{case.name}: non-finite output {got}"
    scale = np.maximum(1.0, np.abs(want))
    assert np.all(np.abs(got - want) <= TOL[precision] * scale), f"{case.name}: {got} vs reference {want}"
    if case.expect is not None:
        expect = np.asarray(case.expect, dtype=np.float64)
        np.testing.assert_allclose(want, expect, rtol=1e-12, atol=1e-12, err_msg=f"reference, {case.name}")
        assert np.all(np.abs(got - expect) <= TOL[precision] * np.maximum(1.0, np.abs(expect)))


# -- whole frames ---------------------------------------------------------

def frame_vs_reference(renderer, scene, w, h, shading, precision):
    frame = renderer.render(scene, w, h, shading=shading, precision=precision)
    want, gb = reference.render(scene, w, h, shading=shading)
    assert np.all(np.isfinite(frame.color))
    np.testing.assert_array_equal(frame.gbuffer.face_id, gb.face_id)
    scale = np.maximum(1.0, np.abs(want))
    assert np.max(np.abs(frame.color - want) / scale) <= TOL[precision]
    return frame


@pytest.mark.parametrize("precision", ["float", "fast"])
def test_light_inside_a_mesh(renderer, precision):
    # The light at the sphere's centre lights only the inside: seen from outside, ambient only.
    scene = simple_scene(lights=[clshade.PointLight((0, 0, 0))])
    frame = frame_vs_reference(renderer, scene, 48, 48, "phong", precision)
    lit = frame.color[frame.gbuffer.covered][:, :3]
    np.testing.assert_allclose(lit, 0.2 * 0.2, atol=TOL[precision])


@pytest.mark.parametrize("precision", ["float", "fast"])
def test_camera_inside_a_mesh(renderer, precision):
    # From the centre of a sphere every pixel sees its inside; the outward normals face away.
    cam = clshade.Camera.look_at((0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=90, near=0.05)
    scene = simple_scene(mesh=shapes.sphere(2.0, 32, 16), camera=cam, lights=[clshade.PointLight((0, 0.5, 0))])
    frame = frame_vs_reference(renderer, scene, 40, 30, "phong", precision)
    assert frame.gbuffer.covered.all()


@pytest.mark.parametrize("precision", ["float", "fast"])
def test_mesh_crossing_the_near_plane(renderer, precision):
    cam = clshade.Camera.look_at((0, 0, 0.9), (0, 0, 0), (0, 1, 0), near=0.5)
    frame = frame_vs_reference(renderer, simple_scene(camera=cam), 48, 36, "phong", precision)
    assert frame.gbuffer.covered.any()


@pytest.mark.parametrize("precision", ["float", "fast"])
@pytest.mark.parametrize("offset", [1e6, 1e7])
def test_very_large_world_coordinates(renderer, precision, offset):
    # Object, camera and light far from the origin, camera close to the object:
    # the host builds eye space in float64, so the image equals the one at the origin.
    shift = np.array([offset, -offset, offset])
    mesh = shapes.torus(1.0, 0.4, 32, 16)
    base = simple_scene(mesh=mesh, lights=[clshade.PointLight((2, 3, 4))],
                        camera=clshade.Camera.look_at((0, 0.5, 3.5), (0, 0, 0), (0, 1, 0)))
    moved = simple_scene(mesh=mesh, model=translation(shift), lights=[clshade.PointLight(tuple(shift + (2, 3, 4)))],
                         camera=clshade.Camera.look_at(tuple(shift + (0, 0.5, 3.5)), tuple(shift), (0, 1, 0)))
    a = renderer.render(base, 64, 48, precision=precision)
    b = frame_vs_reference(renderer, moved, 64, 48, "phong", precision)
    same = a.gbuffer.face_id == b.gbuffer.face_id
    assert same.mean() > 0.995            # silhouettes may move by a snapping step
    assert np.max(np.abs(a.color[same] - b.color[same])) < 1e-4


@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_degenerate_triangles_coincident_vertices_and_slivers(renderer, shading):
    # A plane whose quads are split into a sliver fan plus zero-area triangles
    # and duplicated (coincident) vertices: no NaN anywhere, no hole.
    w = h = 48
    n = 24
    xs = np.linspace(-1, 1, n + 1)
    verts = [[x, -1.0, 0.0] for x in xs] + [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.0]]
    top, dup, extra = n + 1, n + 2, n + 3
    faces = [[i, i + 1, top] for i in range(n)]                       # slivers sharing the apex
    faces += [[0, n // 2, n], [top, dup, top], [extra, extra, extra]]  # zero-area: collinear, repeated ids
    mesh = clshade.Mesh(np.asarray(verts), np.asarray(faces))
    assert np.all(np.isfinite(mesh.vertex_normals))
    cam = clshade.Camera.orthographic((0, 0, 3), (0, 0, 0), (0, 1, 0), height=2.0, near=1, far=5)
    scene = simple_scene(mesh=mesh, camera=cam, lights=[clshade.PointLight((0, 0, 3))])
    frame = frame_vs_reference(renderer, scene, w, h, shading, "float")
    # the triangle (-1,-1) (1,-1) (0,1) covers the pixel centres strictly inside it
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    X, Y = xx / w * 2 - 1, 1 - yy / h * 2
    inside = (Y > -1) & (Y < 1 - 2 * np.abs(X)) & (np.abs(2 * np.abs(X) - (1 - Y)) > 1e-9)
    np.testing.assert_array_equal(frame.gbuffer.covered[inside], True)


def test_sub_pixel_triangles_leave_no_holes(renderer):
    # 20k triangles on a 40 x 40 image: most are smaller than a pixel.
    fine = simple_scene(mesh=shapes.sphere(1.0, 200, 100))
    coarse = simple_scene(mesh=shapes.sphere(1.0, 400, 200))
    a = renderer.render(fine, 40, 40).gbuffer.covered
    b = renderer.render(coarse, 40, 40).gbuffer.covered
    # the silhouette of a unit sphere at distance 4 (fov 45): a disc; compare the interior
    yy, xx = np.mgrid[0:40, 0:40] + 0.5
    r_px = 20 / np.tan(np.radians(22.5)) * np.tan(np.arcsin(1 / 4))
    inner = np.hypot(xx - 20, yy - 20) < r_px - 1
    assert a[inner].all() and b[inner].all()


def test_non_uniform_scaling_keeps_normals_perpendicular():
    model = rotation(30, (0, 1, 1)) @ scaling((3.0, 0.5, 1.0))
    scene = simple_scene(mesh=shapes.sphere(1.0, 24, 12), model=model)
    geom = eye_space_geometry(scene)
    # the transformed face normals must match the normals of the transformed triangles
    true = newell_face_normals(geom.vertices, geom.faces)
    ok = np.linalg.norm(true, axis=1) > 0
    cos = np.sum(true[ok] * geom.face_normals[ok], axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)
    # and every vertex normal stays perpendicular to the surface's tangent directions:
    # edges around a vertex are nearly perpendicular to its normal for a fine mesh
    edges = geom.vertices[geom.faces[:, 1]] - geom.vertices[geom.faces[:, 0]]
    nv = geom.vertex_normals[geom.faces[:, 0]]
    rel = np.abs(np.sum(edges * nv, axis=1)) / np.linalg.norm(edges, axis=1)
    assert np.median(rel) < 0.15


def test_model_matrix_normals_not_modelview(renderer):
    # An ellipsoid x = S u (S = diag(1.5, 0.4, 1), u on the unit sphere):
    # its true normal is the gradient of |S^-1 x|^2, S^-2 x, moved to eye
    # space by the view's rotation.  The eye-space vertex normals must be
    # that at every vertex (the mesh's vertex normals are exact, u); a plain
    # model-view normal, S u, tilts by up to 60 degrees here.  The lit frame
    # agrees with the reference, and tests/test_analytic_frames.py checks
    # such frames against ray-cast ellipsoids.
    s = np.array([1.5, 0.4, 1.0])
    scene = simple_scene(mesh=shapes.sphere(1.0, 32, 16), model=scaling(tuple(s)))
    geom = eye_space_geometry(scene)
    world = scene.objects[0].mesh.vertices * s
    true = (world / s ** 2) @ scene.camera.view[:3, :3].T
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    np.testing.assert_allclose(np.sum(geom.vertex_normals * true, axis=1), 1.0, atol=1e-12)
    frame_vs_reference(renderer, scene, 48, 48, "phong", "float")


def test_double_needs_fp64(renderer):
    # a device without double precision, through the public switch (Target.fp64)
    no_fp64 = clshade.Renderer(renderer.device, target=renderer.target.replace(fp64=False))
    with pytest.raises(clshade.PrecisionError, match="cl_khr_fp64"):
        no_fp64.shade_points([[0, 0, -1]], [[0, 0, 1]], clshade.Material(), [], precision="double")
    with pytest.raises(clshade.PrecisionError, match="cl_khr_fp64"):
        no_fp64.render(simple_scene(), 16, 16, precision="double")


def test_every_catalogue_case_has_a_hand_answer():
    # agreement with the float64 reference alone would let a shared mistake through
    assert [c.name for c in CASES if c.expect is None] == []


# -- exactly on an edge: toon bands and the spot cone ---------------------------

MATTE = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0, 0, 0))


@pytest.mark.parametrize("side", ["reference", "float", "double"])
def test_toon_exactly_on_band_edges(renderer, side):
    # Bands (1.0, 0.8, 0.5).  L = (3, 0, 4) / 5 against N = (0, 0, 1) gives
    # L.N = 0.8 exactly in float32 and float64 (scaled by its largest
    # component to (0.75, 0, 1), length 1.25, z = 1 / 1.25: the correctly
    # rounded 0.8, as is the band edge), and L = N gives exactly 1.  A value
    # on an edge belongs to that band (L.N >= edge): 0.8 and 1.0; with L.N >
    # edge it would fall to 0.5 and 0.8.
    pts, nrm = [[0, 0, -5]] * 2, [[0, 0, 1]] * 2
    lights = [[clshade.PointLight((3, 0, 4, 0), ambient=(0.2, 0.2, 0.2))],
              [clshade.PointLight((0, 0, 1, 0), ambient=(0.2, 0.2, 0.2))]]
    bands = (1.0, 0.8, 0.5)
    for light, band in zip(lights, (0.8, 1.0)):
        if side == "reference":
            got = reference.shade_points(pts[:1], nrm[:1], MATTE, light, toon=bands)
        else:
            got = renderer.shade_points(pts[:1], nrm[:1], MATTE, light, toon=bands, precision=side)
        assert got[0, 0] == pytest.approx(0.02 + 0.6 * band, abs=1e-7)


@pytest.mark.parametrize("side", ["reference", "float", "double"])
def test_spot_exactly_on_the_cone_edge_is_inside(renderer, side):
    # A point is inside the cone when cos(phi) >= cos(cutoff) - SPOT_EDGE_EPS
    # (1e-6).  Put cos(phi) exactly on that threshold, in the arithmetic of the
    # side under test: the spot at (0, 0, t) points along +z, the point (-1,
    # 0, 0) sees it along (1, 0, t), whose length rounds to exactly 1 for
    # |t| < 1e-8 (float64) or 2e-4 (float32), so L = (1, 0, t) and cos(phi) =
    # -L.D = -t.  Choosing t = -(cos(cutoff) - 1e-6), rounded as that side
    # rounds, lands on the edge.  Exponent 0 and N = (1, 0, 0) (L.N = 1):
    # inside gives ka Ia + kd Id = 0.02 + 0.6, outside ambient only.
    # cos(cutoff) about 1e-4 (float32) or within 1e-8 of SPOT_EDGE_EPS (float64)
    cutoff = 90 - math.degrees(1e-4 if side == "float" else 1e-6)
    probe = clshade.SpotLight((0, 0, 0), (0, 0, 1), cutoff)
    if side == "float":
        t = float(-(np.float32(probe.cos_cutoff) - np.float32(reference.SPOT_EDGE_EPS)))
        assert 0 < abs(t) < 2e-4 and np.float32(t) == t
    else:
        t = -(probe.cos_cutoff - reference.SPOT_EDGE_EPS)
        assert 0 < abs(t) < 1e-8
    spot = clshade.SpotLight((0, 0, t), (0, 0, 1), cutoff, exponent=0.0, ambient=(0.2, 0.2, 0.2))
    pts, nrm = [[-1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]
    if side == "reference":
        got = reference.shade_points(pts, nrm, MATTE, [spot])
    else:
        got = renderer.shade_points(pts, nrm, MATTE, [spot], precision=side)
    assert got[0, 0] == pytest.approx(0.62, abs=1e-6)
