"""TOML scene files: the example scenes, round trips, meshes by name and path, errors naming the key."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import clshade
from clshade import scenefile, shapes
from clshade.demo import demo_scene

SCENES = Path(__file__).resolve().parents[1] / "scenes"

MINIMAL = """
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]

[[objects]]
mesh = "sphere"
args = { theta = 16, phi = 8 }

[[lights]]
type = "point"
position = [2, 3, 4]
"""


def _same_scene(a: clshade.Scene, b: clshade.Scene):
    assert a.camera == b.camera and a.lights == b.lights and a.background == b.background
    assert len(a.objects) == len(b.objects)
    for oa, ob in zip(a.objects, b.objects):
        assert oa.material == ob.material
        np.testing.assert_array_equal(oa.model, ob.model)
        np.testing.assert_array_equal(oa.mesh.vertices, ob.mesh.vertices)
        np.testing.assert_array_equal(oa.mesh.faces, ob.mesh.faces)
        np.testing.assert_allclose(oa.mesh.vertex_normals, ob.mesh.vertex_normals, atol=1e-12)
        np.testing.assert_allclose(oa.mesh.face_normals, ob.mesh.face_normals, atol=1e-12)


@pytest.mark.parametrize("path", sorted(SCENES.glob("*.toml")), ids=lambda p: p.name)
def test_example_scenes_load_and_render(path, renderer):
    sf = scenefile.load(path)
    frame = sf.render(renderer, width=32, height=24)
    assert frame.color.shape == (24, 32, 4)
    assert np.all(np.isfinite(frame.color)) and (frame.gbuffer.face_id >= 0).any()


def test_demo_file_is_the_demo_scene():
    sf = scenefile.load(SCENES / "demo.toml")
    _same_scene(sf.scene, demo_scene())
    assert (sf.width, sf.height, sf.shading) == (800, 600, "phong")


def test_defaults_and_round_trip_text():
    sf = scenefile.loads(MINIMAL)
    assert (sf.width, sf.height, sf.shading, sf.specular, sf.precision, sf.toon) == (800, 600, "phong", "blinn", "float", True)
    assert sf.scene.background == (0, 0, 0, 1) and sf.scene.camera.up == (0, 1, 0)
    assert sf.scene.objects[0].material == clshade.Material()
    again = scenefile.loads(scenefile.dumps(sf))
    _same_scene(again.scene, sf.scene)
    assert again.render_kwargs() == sf.render_kwargs()


def test_round_trip_every_light_kind_camera_and_settings(tmp_path):
    text = """
[image]
width = 64
height = 48
background = [0.1, 0.2, 0.3, 0.5]
[render]
shading = "toon"
specular = "phong"
precision = "double"
toon = [0.8, 0.4, 0.0]
[camera]
eye = [1, 2, 5]
at = [0, 0, 0]
up = [0, 0, 1]
projection = "orthographic"
height = 3.0
near = 0.5
far = 20
[materials.shiny]
diffuse = [0.2, 0.4, 0.6, 0.9]
shininess = 0
[[objects]]
mesh = "cube"
material = "shiny"
translate = [1, 0, 0]
rotate = [[90, 0, 0, 1], [45, 1, 0, 0]]
scale = [1, 2, 3]
[[objects]]
mesh = "torus"
args = { ring_radius = 1.5, u = 12, v = 6 }
material = { ambient = [0, 0, 0], shininess = 5 }
[[lights]]
type = "point"
position = [0, 4, 0, 1]
attenuation = [1, 0.1, 0.01]
[[lights]]
type = "directional"
direction = [0, -1, -1]
diffuse = [0.3, 0.3, 0.3]
[[lights]]
type = "spot"
position = [0, 5, 0]
direction = [0, -1, 0]
cutoff = 30
exponent = 4
"""
    src = tmp_path / "a.toml"
    src.write_text(text)
    sf = scenefile.load(src)
    assert sf.toon == (0.8, 0.4, 0.0) and sf.scene.camera.projection == "orthographic"
    point, sun, spot = sf.scene.lights
    assert sun.position == (0, 1, 1, 0)                 # towards the light, w = 0
    assert isinstance(spot, clshade.SpotLight) and spot.cutoff == 30
    want = (clshade.transforms.translation((1, 0, 0)) @ clshade.transforms.rotation(45, (1, 0, 0))
            @ clshade.transforms.rotation(90, (0, 0, 1)) @ clshade.transforms.scaling((1, 2, 3)))
    np.testing.assert_allclose(sf.scene.objects[0].model, want, atol=1e-15)
    out = scenefile.save(sf, tmp_path / "sub_b.toml")
    again = scenefile.load(out)
    _same_scene(again.scene, sf.scene)
    assert again.render_kwargs() == sf.render_kwargs() and (again.width, again.height) == (64, 48)
    assert "[materials.shiny]" in out.read_text()


def test_mesh_by_path_and_scene_made_in_code(tmp_path, renderer):
    (tmp_path / "models").mkdir()
    shapes.cube().to_pyvista().save(str(tmp_path / "models" / "box.vtp"))
    (tmp_path / "s.toml").write_text(MINIMAL.replace('mesh = "sphere"\nargs = { theta = 16, phi = 8 }',
                                                      'mesh = "models/box.vtp"'))
    sf = scenefile.load(tmp_path / "s.toml")
    assert sf.meshes[0].path == (tmp_path / "models" / "box.vtp").resolve()
    assert sf.scene.objects[0].mesh.n_faces == 12
    # a scene built in code: its meshes are written beside the scene file
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], float)
    scene = clshade.Scene([clshade.Object(clshade.Mesh(verts, [[0, 1, 2]]))], [clshade.PointLight((0, 0, 3))],
                          clshade.Camera.look_at((0.3, 0.3, 3), (0.3, 0.3, 0), (0, 1, 0)))
    path = scenefile.save(scene, tmp_path / "code.toml", width=40, height=30, shading="flat")
    assert (tmp_path / "code-object0.vtp").is_file()
    back = scenefile.load(path)
    _same_scene(back.scene, scene)
    a = renderer.render(scene, 40, 30, shading="flat")
    b = back.render(renderer)
    np.testing.assert_array_equal(a.color, b.color)


BAD = [
    ("[camera]\neye = [0, 0, 4]\nat = [0, 0, 0]\n", "objects: missing"),
    ("[[objects]]\nmesh = 'sphere'\n", "camera: missing"),
    (MINIMAL + "\nbogus = 1\n", "bogus: unknown key"),
    (MINIMAL.replace("eye = [0, 0, 4]", "eye = [0, 0]"), r"camera.eye: expected an array of 3 numbers"),
    (MINIMAL.replace("eye = [0, 0, 4]", "eye = [0, 0, 0]"), r"camera.eye, at: the camera needs eye != at"),
    (MINIMAL.replace("eye = [0, 0, 4]", "eye = 'up there'"), r"camera.eye: expected an array"),
    (MINIMAL.replace("at = [0, 0, 0]", "at = [0, 0, 0]\nfov_y = 200"), r"camera.fov_y: expected degrees in \(0, 180\)"),
    (MINIMAL.replace('"sphere"', '"sphre"'), r"objects\[0\].mesh: expected a built-in name .*no such file"),
    (MINIMAL.replace("theta = 16", "radiu = 2"), r"objects\[0\].args.radiu: unknown argument of 'sphere'"),
    (MINIMAL.replace("theta = 16", "theta = 1.5"), r"objects\[0\].args.theta: expected a positive integer"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "material = 'gold'"), r"objects\[0\].material: no material named 'gold'"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "material = { diffuse = [1, -1, 0] }"),
     r"objects\[0\].material.diffuse: colour components must be >= 0"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "model = [[1, 0], [0, 1]]"), r"objects\[0\].model: expected a 4x4"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "scale = 0"), r"objects\[0\].model: the 3x3 part must be invertible"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "rotate = [30, 0, 0, 0]"), r"objects\[0\].rotate: .*non-zero axis"),
    (MINIMAL.replace("args = { theta = 16, phi = 8 }", "translate = [1, 2, 3]\nmodel = [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]"),
     r"objects\[0\].model: give either model or translate"),
    (MINIMAL.replace('type = "point"', 'type = "laser"'), r"lights\[0\].type: expected one of 'point', 'directional', 'spot', got 'laser'"),
    (MINIMAL.replace('type = "point"', 'type = "spot"'), r"lights\[0\].direction: missing"),
    (MINIMAL.replace('type = "point"', 'type = "directional"'), r"lights\[0\].position: unknown key"),
    (MINIMAL + 'cutoff = 10\n', r"lights\[0\].cutoff: unknown key"),
    (MINIMAL + 'attenuation = [0, 0, 0]\n', r"lights\[0\].attenuation: \(kc, kl, kq\) must not all be 0"),
    (MINIMAL + '\n[image]\nwidth = "800"\n', r"image.width: expected a positive integer"),
    (MINIMAL + '\n[image]\nheight = 0\n', r"image.height: expected an integer in \[1, 16384\]"),
    (MINIMAL + '\n[render]\nshading = "cel"\n', r"render.shading: expected one of 'flat', 'gouraud', 'phong', 'toon'"),
    (MINIMAL + '\n[render]\ntoon = [2.0]\n', r"render.toon"),
    ("[camera\n", r"invalid TOML"),
]


@pytest.mark.parametrize("text, message", BAD, ids=[m[:40] for _, m in BAD])
def test_errors_name_the_key(text, message):
    with pytest.raises(clshade.ValidationError, match=message):
        scenefile.loads(text)


def test_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such scene file"):
        scenefile.load(tmp_path / "nope.toml")
    (tmp_path / "junk.ply").write_text("not a mesh")
    (tmp_path / "s.toml").write_text(MINIMAL.replace('mesh = "sphere"\nargs = { theta = 16, phi = 8 }',
                                                      'mesh = "junk.ply"'))
    with pytest.raises(clshade.ValidationError, match=r"objects\[0\].mesh: path: .*no usable mesh"):
        scenefile.load(tmp_path / "s.toml")
    with pytest.raises(clshade.ValidationError, match="mesh was made in code"):
        scene = clshade.Scene([clshade.Object(shapes.cube())], [], clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
        scenefile.dumps(scenefile.SceneFile(scene))


def test_light_range_round_trips():
    sf = scenefile.loads(MINIMAL + "range = 5.5\n")
    assert sf.scene.lights[0].range == 5.5
    assert scenefile.loads(scenefile.dumps(sf)).scene.lights == sf.scene.lights
    with pytest.raises(clshade.ValidationError, match=r"lights\[0\].range"):
        scenefile.loads(MINIMAL + "range = -1\n")
