"""Bad input: every public constructor and function rejects it before any
kernel runs, with a ValidationError that names the argument."""
import os

import numpy as np
import pytest

import clshade
from clshade import shapes

from conftest import simple_scene

V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
F = np.array([[0, 1, 2]])
CAM = dict(eye=(0, 0, 3), at=(0, 0, 0), up=(0, 1, 0))


def raises(name, fn, *args, **kw):
    with pytest.raises(clshade.ValidationError) as info:
        fn(*args, **kw)
    assert name in str(info.value), f"message does not name {name!r}: {info.value}"
    return str(info.value)


# -- Mesh --------------------------------------------------------------------
@pytest.mark.parametrize("vertices,faces,name", [
    (V[:, :2], F, "vertices"),                                   # (N, 2)
    (np.where(V == 1, np.nan, V), F, "vertices"),                # NaN
    (np.where(V == 1, np.inf, V), F, "vertices"),                # Inf
    (np.zeros((0, 3)), np.zeros((0, 3), int), "vertices"),       # empty mesh
    (V, np.zeros((0, 3), int), "faces"),                         # no triangles
    (V, F.astype(float), "faces"),                               # float indices
    (V, np.array([[0, 1, -1]]), "faces"),                        # negative index
    (V, np.array([[0, 1, 3]]), "faces"),                         # out of range
    (V, np.array([[0, 1, 2, 0]]), "faces"),                      # quads, not triangles
    ([["a", "b", "c"]], F, "vertices"),                          # not numbers
])
def test_bad_mesh(vertices, faces, name):
    raises(name, clshade.Mesh, vertices, faces)


def test_mesh_accepts_float32_and_float64():
    a = clshade.Mesh(V.astype(np.float32), F)
    b = clshade.Mesh(V, F.astype(np.int64))
    assert a.vertices.dtype == b.vertices.dtype == np.float64
    np.testing.assert_array_equal(a.vertices, b.vertices)


def test_bad_given_normals():
    raises("vertex_normals", clshade.Mesh, V, F, vertex_normals=np.zeros((2, 3)))
    raises("face_normals", clshade.Mesh, V, F, face_normals=np.full((1, 3), np.nan))


# -- Material ------------------------------------------------------------------
@pytest.mark.parametrize("kw,name", [
    (dict(diffuse=(-0.1, 0.5, 0.5)), "diffuse"),
    (dict(ambient=(0.1, 0.2)), "ambient"),
    (dict(specular=(0.1, 0.2, 0.3, 0.4, 0.5)), "specular"),
    (dict(diffuse=(0.5, np.nan, 0.5)), "diffuse"),
    (dict(diffuse=(0.5, 0.5, 0.5, 1.5)), "alpha"),
    (dict(shininess=-1), "shininess"),
    (dict(shininess=np.inf), "shininess"),
    (dict(shininess="shiny"), "shininess"),
])
def test_bad_material(kw, name):
    raises(name, clshade.Material, **kw)


# -- Lights ----------------------------------------------------------------------
@pytest.mark.parametrize("kw,name", [
    (dict(position=(1, 2)), "position"),
    (dict(position=(1, np.nan, 2)), "position"),
    (dict(position=(0, 0, 0, 0)), "position"),                 # directional with no direction
    (dict(position=(0, 0, 1e-31, 0)), "position"),             # too small: the kernels see no direction
    (dict(position=(1, 2, 3), range=0), "range"),
    (dict(position=(1, 2, 3), range=1e-50), "range"),          # rounds to 0 in float32: "no range"
    (dict(position=(1e19, 0, 0)), "position"),                 # overflows float lighting
    (dict(position=(1, 2, 3), attenuation=(0, 0, 0)), "attenuation"),
    (dict(position=(1, 2, 3), attenuation=(1, -0.1, 0)), "attenuation"),
    (dict(position=(1, 2, 3), diffuse=(-1, 0, 0)), "diffuse"),
])
def test_bad_point_light(kw, name):
    raises(name, clshade.PointLight, **kw)


@pytest.mark.parametrize("kw,name", [
    (dict(direction=(0, 0, 0)), "direction"),
    (dict(cutoff=120), "cutoff"),
    (dict(cutoff=-5), "cutoff"),
    (dict(cutoff=179.9), "cutoff"),
    (dict(exponent=-1), "exponent"),
    (dict(position=(0, 1, 0, 0)), "position"),                # a spotlight needs a position
])
def test_bad_spot_light(kw, name):
    args = dict(position=(0, 3, 0), direction=(0, -1, 0), cutoff=30, exponent=2)
    args.update(kw)
    raises(name, clshade.SpotLight, **args)


def test_the_smallest_range_and_direction_light_as_the_reference(renderer):
    """A range of 1e-30 (the smallest allowed) reaches nothing; a directional
    light's direction of 1e-29 lights as its unit direction, in every build."""
    from clshade import reference
    p, n = np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 1.0]])
    material = clshade.Material()
    for lights in ([clshade.PointLight((0, 0, 1.5), range=1e-30)],
                   [clshade.PointLight((0, 0, 1e-29, 0))]):
        want = reference.shade_points(p, n, material, lights)
        for precision in ("float", "double"):
            for specialize in (True, False):
                got = renderer.shade_points(p, n, material, lights, precision=precision, specialize=specialize)
                np.testing.assert_allclose(got, want, atol=1e-6)
    assert reference.shade_points(p, n, material, [clshade.PointLight((0, 0, 1e-29, 0))])[0, 0] > 1.0


def test_spot_cutoff_edges_accepted():
    for c in (0, 90, 180):
        assert clshade.SpotLight((0, 1, 0), (0, -1, 0), c).cutoff == c


# -- Camera ----------------------------------------------------------------------
@pytest.mark.parametrize("kw,name", [
    (dict(eye=(1, 1, 1), at=(1, 1, 1)), "eye"),
    (dict(up=(0, 0, 2)), "up"),                                # parallel to the view direction
    (dict(up=(0, 0, 0)), "up"),
    (dict(near=0), "near"),
    (dict(near=-1), "near"),
    (dict(near=5, far=5), "far"),
    (dict(near=5, far=1), "far"),
    (dict(fov_y=0), "fov_y"),
    (dict(fov_y=180), "fov_y"),
    (dict(eye=(0, np.inf, 3)), "eye"),
])
def test_bad_camera(kw, name):
    args = dict(CAM)
    args.update(kw)
    raises(name, clshade.Camera.look_at, **args)


def test_bad_orthographic_height():
    raises("height", clshade.Camera.orthographic, height=0, **CAM)


# -- Object and Scene ------------------------------------------------------------
def test_bad_object():
    mesh = clshade.Mesh(V, F)
    raises("mesh", clshade.Object, V)
    raises("material", clshade.Object, mesh, material="red")
    raises("model", clshade.Object, mesh, model=np.eye(3))
    raises("model", clshade.Object, mesh, model=np.diag([1.0, 1.0, 0.0, 1.0]))           # flattens the mesh
    m = np.eye(4)
    m[3, 0] = 1
    raises("model", clshade.Object, mesh, model=m)                                      # projective, not affine
    raises("model", clshade.Object, mesh, model=np.full((4, 4), np.nan))


def test_bad_scene():
    obj = clshade.Object(clshade.Mesh(V, F))
    cam = clshade.Camera.look_at(**CAM)
    raises("objects", clshade.Scene, [], [], cam)
    raises("objects[1]", clshade.Scene, [obj, "x"], [], cam)
    raises("lights[0]", clshade.Scene, [obj], ["sun"], cam)
    raises("camera", clshade.Scene, [obj], [], "camera")
    raises("background", clshade.Scene, [obj], [], cam, background=(1, 1))


def test_eye_space_coordinates_bounded(renderer):
    far = clshade.Object(clshade.Mesh(V * 1e18, F), model=np.diag([100.0, 100.0, 100.0, 1.0]))
    scene = clshade.Scene([far], [clshade.PointLight((0, 0, 1))], clshade.Camera.look_at(**CAM))
    raises("objects[0]", renderer.render, scene, 8, 8)


# -- render and shade_points -------------------------------------------------------
@pytest.mark.parametrize("kw,name", [
    (dict(width=0), "width"),
    (dict(height=-3), "height"),
    (dict(width=10.5), "width"),
    (dict(width=100000), "width"),
    (dict(width=16384, height=16384), "width, height"),        # beyond host memory: clear error, no crash
    (dict(shading="gooch"), "shading"),
    (dict(specular="cook-torrance"), "specular"),
    (dict(precision="half"), "precision"),
    (dict(shading="toon", toon=(0.5, 1.5)), "toon"),
    (dict(shading="toon", toon=(0.5, 0.5)), "toon"),
    (dict(shading="toon", toon=None), "toon"),
])
def test_bad_render_arguments(renderer, kw, name):
    args = dict(width=16, height=16)
    args.update(kw)
    raises(name, renderer.render, simple_scene(mesh=shapes.cube()), **args)


def test_render_needs_a_scene(renderer):
    raises("scene", renderer.render, "scene.toml", 8, 8)


@pytest.mark.parametrize("positions,normals,name", [
    (np.zeros((4, 2)), np.zeros((4, 3)), "positions"),
    (np.zeros((4, 3)), np.zeros((3, 3)), "normals"),
    (np.full((4, 3), np.nan), np.zeros((4, 3)), "positions"),
    (np.zeros((4, 3)), np.full((4, 3), -np.inf), "normals"),
    (np.full((1, 3), 1e20), np.zeros((1, 3)), "positions"),
])
def test_bad_shade_points(renderer, positions, normals, name):
    raises(name, renderer.shade_points, positions, normals, clshade.Material(), [clshade.PointLight((0, 0, 1))])


def test_shade_points_bad_material_and_lights(renderer):
    p = np.zeros((1, 3))
    raises("material", renderer.shade_points, p, p, "gold", [])
    raises("lights[0]", renderer.shade_points, p, p, clshade.Material(), [(1, 2, 3)])


def test_reference_validates_the_same_way():
    from clshade import reference
    raises("normals", reference.shade_points, np.zeros((2, 3)), np.zeros((1, 3)), clshade.Material(), [])
    raises("specular", reference.shade_points, np.zeros((1, 3)), np.zeros((1, 3)), clshade.Material(), [],
           specular="ward")


def test_nothing_runs_before_validation(renderer, monkeypatch):
    # A bad argument is rejected before any program is built or kernel queued.
    calls = []
    monkeypatch.setattr(renderer, "enqueue", lambda *a, **k: calls.append(a))
    monkeypatch.setattr(renderer.programs, "kernels", lambda *a, **k: calls.append(a))
    with pytest.raises(clshade.ValidationError):
        renderer.shade_points(np.zeros((2, 3)), np.zeros((2, 3)), clshade.Material(), [], toon=(2.0,))
    with pytest.raises(clshade.ValidationError):
        renderer.render(simple_scene(), 16, 16, precision="quad")
    for bad in ("frame.gbuffer", np.zeros((16, 16))):
        with pytest.raises(clshade.ValidationError, match="gbuffer: expected a clshade.GBuffer"):
            renderer.render(simple_scene(), 16, 16, gbuffer=bad)
    for setting in ({"rasterizer": "opengl"}, {"tiled": "yes"}, {"specialize": "no"}, {"specular": "ward"},
                    {"shading": "toon", "toon": None}):
        with pytest.raises(clshade.ValidationError, match=next(iter(setting)) if "toon" not in setting else "toon"):
            renderer.render(simple_scene(), 16, 16, **setting)
    assert calls == []


# -- arguments that numpy or Python would take some other way ------------------------
def test_switches_take_true_or_false_only(renderer):
    """A string such as "no" is truthy, an array has no single truth value:
    each switch names itself instead of running as True or failing in numpy."""
    p, n = np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]])
    for bad in ("no", None, 0, np.array([True, False])):
        raises("specialize", renderer.shade_points, p, n, clshade.Material(), [], specialize=bad)
        raises("skip_hidden_faces", clshade.Renderer, renderer.device, skip_hidden_faces=bad)
        raises("keep_normals", clshade.Mesh.from_pyvista, shapes.sphere().to_pyvista(), keep_normals=bad)
    raises("tiled", renderer.render, simple_scene(), 16, 16, tiled=np.array([1, 2]))
    for bad in (True, np.array([1, 1]), 1.0):
        raises("vector_width", clshade.Renderer, renderer.device, vector_width=bad)
    assert clshade.Renderer(renderer.device, vector_width=1).target.points_per_item == 1


def test_ragged_faces_name_the_argument(renderer):
    raises("faces", clshade.Mesh, V, [[0, 1, 2], [0, 1]])
    raises("faces", renderer.interpolate_colors, [0], [[1, 0, 0]], [[0, 1, 2], [0]], np.ones((3, 4)))


def test_an_empty_device_name_is_refused_not_taken_as_any_device():
    raises("device", clshade.Renderer, "")
    raises("device", clshade.Renderer, "   ")


def test_a_folder_that_cannot_hold_the_file_is_named_not_the_temporary(tmp_path):
    from clshade import atomicio
    if not os.path.isdir("/proc"):
        pytest.skip("no /proc here")
    with pytest.raises(OSError) as info:                   # /proc takes no new files, even from root
        atomicio.write_bytes("/proc/clshade.png", b"x", name="path")
    assert "path: cannot create a file beside '/proc/clshade.png'" in str(info.value)
    assert ".tmp" not in str(info.value)


def test_vectors_of_any_magnitude_are_judged_by_their_direction():
    """An up vector, a view direction or an axis of 1e300 or 1e-300 had a length
    of inf or 0 in float64: errors named the wrong argument ("up: parallel")
    or a rotation came out as the identity."""
    from clshade import transforms
    base = clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0))
    for up in ((0, 1e-300, 0), (0, 1e308, 0), (1e-300, 1e-300, 0), (1e308, 1e308, 0)):
        cam = clshade.Camera.look_at((0, 0, 3), (0, 0, 0), up)
        unit = np.asarray(up) / np.max(np.abs(up))
        want = clshade.Camera.look_at((0, 0, 3), (0, 0, 0), tuple(unit)).view
        np.testing.assert_allclose(cam.view, want, rtol=0, atol=1e-15)
    assert np.array_equal(clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 2.0 ** 500, 0)).view, base.view)
    raises("eye", clshade.Camera.look_at, (0, 0, 1e300), (0, 0, 0), (0, 1, 0))
    raises("up", clshade.Camera.look_at, (0, 0, 3), (0, 0, 0), (0, 0, 1e-300))      # parallel, of any size
    objs = [clshade.Object(shapes.sphere(1.0, 8, 4))]
    assert np.array_equal(clshade.Camera.fit(objs, direction=(0, 0, -1e300)).view,
                          clshade.Camera.fit(objs, direction=(0, 0, -1)).view)
    raises("margin", clshade.Camera.fit, objs, margin=1e300)
    for axis in ((0, 0, 1e300), (0, 0, 1e-300)):
        np.testing.assert_array_equal(transforms.rotation(30, axis), transforms.rotation(30, (0, 0, 1)))
    np.testing.assert_array_equal(transforms.rotation(30, (1, 2, 3)),        # the plain length's bits
                                  _rodrigues(30, np.array([1.0, 2.0, 3.0]) / np.linalg.norm([1.0, 2.0, 3.0])))


def _rodrigues(angle, a):
    t = np.radians(angle)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    m = np.eye(4)
    m[:3, :3] = np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * (k @ k)
    return m


def test_scene_file_directions_that_are_not_finite_are_named():
    from clshade import scenefile
    text = """
[camera]
eye = [0, 0, 3]
at = [0, 0, 0]
up = [0, 1, 0]
[[objects]]
mesh = "sphere"
rotate = [30, 0, nan, 1]
[[lights]]
type = "directional"
direction = [nan, 0, 0]
"""
    with pytest.raises(clshade.ValidationError, match=r"rotate: expected \[angle, x, y, z\] with a finite non-zero"):
        scenefile.loads(text)
    with pytest.raises(clshade.ValidationError, match="direction: expected a finite non-zero direction"):
        scenefile.loads(text.replace("rotate = [30, 0, nan, 1]", "rotate = [30, 0, 0, 1]"))
