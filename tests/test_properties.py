"""Property tests (hypothesis): random points, lights and materials, including
degenerate ones; invariances of whole frames; rasterizer coverage."""
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import clshade
from clshade import reference, shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import coverage_count, rasterize
from clshade.transforms import rotation, scaling, translation

from conftest import DOUBLE_TOL, FLOAT_TOL, simple_scene

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])

coord = st.floats(-20, 20, allow_nan=False, width=32)
unit_float = st.floats(0, 1, allow_nan=False, width=32)
colour = st.tuples(unit_float, unit_float, unit_float)
vec3 = st.tuples(coord, coord, coord)
# normals include exact zeros and tiny vectors
normal = st.one_of(vec3, st.just((0.0, 0.0, 0.0)), st.tuples(*(st.floats(-1e-35, 1e-35),) * 3))


@st.composite
def point_light(draw):
    w = draw(st.sampled_from([0.0, 1.0]))
    pos = draw(vec3)
    assume(w == 1.0 or max(abs(c) for c in pos) > 1e-3)
    att = draw(st.tuples(st.floats(0, 2, width=32), st.floats(0, 1, width=32), st.floats(0, 1, width=32)))
    assume(sum(att) > 0)
    return clshade.PointLight((*pos, w), ambient=draw(colour), diffuse=draw(colour), specular=draw(colour),
                              attenuation=att)


@st.composite
def spot_light(draw):
    d = draw(vec3)
    assume(max(abs(c) for c in d) > 1e-3)
    cutoff = draw(st.one_of(st.floats(0, 90), st.just(180.0), st.just(90.0), st.just(0.0)))
    return clshade.SpotLight(draw(vec3), d, cutoff, draw(st.floats(0, 64)), ambient=draw(colour),
                             diffuse=draw(colour), specular=draw(colour))


material = st.builds(lambda a, d, s, sh: clshade.Material(a, d, s, sh), colour, colour, colour,
                     st.one_of(st.floats(0, 200), st.just(0.0), st.just(1e4)))
lights = st.lists(st.one_of(point_light(), spot_light()), min_size=0, max_size=4)


def upper_bound(p, m, lights):
    """Sum over lights of ka Ia + att (kd Id + ks Is): no lit point can exceed it."""
    total = np.zeros((p.shape[0], 3))
    for light in lights:
        pos = np.asarray(light.position)
        att = np.ones(p.shape[0])
        if pos[3] != 0:
            d = np.linalg.norm(pos[:3] - p, axis=1)
            kc, kl, kq = light.attenuation
            att = 1.0 / np.maximum(kc + kl * d + kq * d * d, reference.ATT_MIN_DENOM)
        total += np.multiply(m.ambient[:3], light.ambient[:3])
        total += att[:, None] * (np.multiply(m.diffuse[:3], light.diffuse[:3])
                                 + np.multiply(m.specular[:3], light.specular[:3]))
    return total


def well_conditioned(p, n, lights, margin):
    """Points away from the model's discontinuities (L.N = 0 gates specular,
    the cone's edge, L = -E), where float and float64 must agree."""
    ok = np.ones(p.shape[0], bool)
    scale = np.max(np.abs(n), axis=1)            # normals of any length count: the host scales them
    scaled = n / np.where(scale > 0, scale, 1)[:, None]
    nn = np.linalg.norm(scaled, axis=1)
    N = scaled / np.where(nn > 0, nn, 1)[:, None]
    E = -p / np.maximum(np.linalg.norm(p, axis=1), 1e-300)[:, None]
    ok &= np.linalg.norm(p, axis=1) > 1e-3
    for light in lights:
        pos = np.asarray(light.position)
        L = pos[:3] - p * pos[3]
        dist = np.linalg.norm(L, axis=1)
        ok &= dist > 1e-3
        L = L / np.maximum(dist, 1e-300)[:, None]
        ok &= np.abs(np.sum(L * N, axis=1)) > margin
        ok &= np.linalg.norm(L + E, axis=1) > 1e-3
        if isinstance(light, clshade.SpotLight) and light.cutoff != 180:
            cos_phi = -(L @ np.asarray(light.direction))
            ok &= np.abs(cos_phi - light.cos_cutoff) > margin
    return ok


@SETTINGS
@given(pts=st.lists(st.tuples(vec3, normal), min_size=1, max_size=24), m=material, ls=lights,
       specular=st.sampled_from(["blinn", "phong"]))
def test_random_lighting_is_finite_bounded_and_matches_reference(renderer, pts, m, ls, specular):
    p = np.array([a for a, _ in pts], float)
    n = np.array([b for _, b in pts], float)
    got = renderer.shade_points(p, n, m, ls, specular=specular).astype(np.float64)
    dbl = renderer.shade_points(p, n, m, ls, specular=specular, precision="double")
    want = reference.shade_points(p, n, m, ls, specular=specular)
    assert np.all(np.isfinite(got)) and np.all(np.isfinite(dbl))
    bound = upper_bound(p, m, ls)
    assert np.all(got[:, :3] >= 0)
    assert np.all(got[:, :3] <= bound * (1 + 1e-5) + 1e-6)
    scale = np.maximum(1.0, np.abs(want))
    ok = well_conditioned(p, n, ls, 1e-3)
    assert np.all(np.abs(got - want)[ok] <= FLOAT_TOL * scale[ok] * 4)
    ok = well_conditioned(p, n, ls, 1e-9)
    assert np.all(np.abs(dbl - want)[ok] <= DOUBLE_TOL * scale[ok])


def random_rigid(draw_angle, axis, shift):
    return translation(shift) @ rotation(draw_angle, axis)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(angle=st.floats(-180, 180), axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1)),
       shift=st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50)))
def test_rigid_motion_of_the_whole_scene_leaves_the_image(renderer, angle, axis, shift):
    M = random_rigid(angle, axis, shift)
    mesh = shapes.torus(1.0, 0.4, 24, 12)
    light = np.array([2.0, 3.0, 4.0, 1.0])
    spot_pos, spot_dir = np.array([0.0, 3.0, 1.0, 1.0]), np.array([0.0, -1.0, -0.3])
    eye, at, up = np.array([0.3, 1.0, 3.5, 1.0]), np.array([0.0, 0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0])

    def scene(T):
        return clshade.Scene(
            [clshade.Object(mesh, clshade.Material(shininess=30), T @ rotation(50, (1, 0, 0)))],
            [clshade.PointLight(tuple((T @ light)[:3])),
             clshade.SpotLight(tuple((T @ spot_pos)[:3]), tuple(T[:3, :3] @ spot_dir), 30, 5)],
            clshade.Camera.look_at(tuple((T @ eye)[:3]), tuple((T @ at)[:3]), tuple(T[:3, :3] @ up)))

    a = renderer.render(scene(np.eye(4)), 48, 40)
    b = renderer.render(scene(M), 48, 40)
    same = a.gbuffer.face_id == b.gbuffer.face_id
    assert same.mean() > 0.99                      # a snapping step may move a silhouette pixel
    assert np.max(np.abs(a.color[same] - b.color[same])) < 1e-4


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(factor=st.floats(1.0, 10.0), which=st.integers(0, 1), shading=st.sampled_from(clshade.SHADINGS))
def test_brighter_light_never_darkens(renderer, factor, which, shading):
    base = [clshade.PointLight((2, 3, 4), ambient=(0.1, 0.1, 0.1), diffuse=(0.5, 0.4, 0.3), specular=(0.3, 0.3, 0.3)),
            clshade.SpotLight((0, 3, 1), (0, -1, -0.3), 35, 4, ambient=(0.05, 0.05, 0.05), diffuse=(0.3, 0.3, 0.5))]
    brighter = list(base)
    L = base[which]
    import dataclasses
    brighter[which] = dataclasses.replace(L, ambient=tuple(c * factor for c in L.ambient[:3]),
                                          diffuse=tuple(c * factor for c in L.diffuse[:3]),
                                          specular=tuple(c * factor for c in L.specular[:3]))
    a = renderer.render(simple_scene(lights=base), 40, 40, shading=shading)
    b = renderer.render(simple_scene(lights=brighter), 40, 40, shading=shading)
    assert np.all(b.color >= a.color - 1e-6)


@settings(max_examples=25, deadline=None)
@given(sx=st.floats(0.3, 2), sy=st.floats(0.3, 2), sz=st.floats(0.3, 2), angle=st.floats(-180, 180),
       axis=st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(0.1, 1)),
       cx=st.floats(-0.7, 0.7), cy=st.floats(-0.7, 0.7))
def test_closed_convex_mesh_covers_its_silhouette_exactly_twice(sx, sy, sz, angle, axis, cx, cy):
    # A convex closed mesh seen from outside: every pixel inside its silhouette
    # is covered by exactly one front and one back triangle: coverage 0 or 2,
    # never 1 (a hole) or 3 (an overlap).
    model = translation((cx, cy, 0)) @ rotation(angle, axis) @ scaling((sx, sy, sz))
    scene = simple_scene(mesh=shapes.sphere(0.5, 20, 10), model=model,
                         camera=clshade.Camera.look_at((0, 0, 6), (0, 0, 0), (0, 1, 0)))
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    counts = coverage_count(geom, proj, 48, 48)
    assert set(np.unique(counts)) <= {0, 2}
    gb = rasterize(geom, proj, 48, 48)
    np.testing.assert_array_equal(gb.covered, counts == 2)


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shading=st.sampled_from(clshade.SHADINGS), precision=st.sampled_from(["float", "fast", "double"]))
def test_same_input_gives_bitwise_identical_frame(renderer, shading, precision):
    scene = simple_scene(mesh=shapes.torus(1.0, 0.4, 24, 12))
    a = renderer.render(scene, 40, 32, shading=shading, precision=precision)
    b = renderer.render(scene, 40, 32, shading=shading, precision=precision)
    assert np.array_equal(a.color, b.color)
    assert np.array_equal(a.gbuffer.face_id, b.gbuffer.face_id)
