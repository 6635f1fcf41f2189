"""Whole frames: every mode against the float64 reference frame, the lecture's
interpolation example, golden images, and frame bookkeeping."""
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import clshade
from clshade import reference, shapes
from clshade.transforms import rotation, translation

from conftest import simple_scene

GOLDEN = Path(__file__).parent / "golden"
# Set CLSHADE_REGEN_GOLDEN=1 to rewrite the golden images.  They are made by
# the float64 numpy reference (clshade.reference.render), never by the kernels;
# but that reference rasterizes with the library's own rasterizer, so before
# writing anything the rasterizer is checked against the analytic oracle
# (tests/analytic.py): a rasterizer bug is refused, not blessed.
REGEN = os.environ.get("CLSHADE_REGEN_GOLDEN") == "1"


def rasterizer_problems() -> list:
    """The reference's G-buffer of an analytic scene (a wall, a sphere, an
    ellipsoid; perspective and orthographic) against the ray cast."""
    import analytic as A
    shapes = [A.Rectangle((0, 0, -1.5), (2.6, 0, 0), (0, 1.8, 0.4)), A.Ellipsoid((-0.6, 0.1, 0.3), (0.8,) * 3),
              A.Ellipsoid((0.9, -0.2, 0.2), (0.7, 0.35, 0.5), rotation(35, (1, 2, 0.5))[:3, :3])]
    problems = []
    for cam in (clshade.Camera.look_at((0.3, 0.5, 5), (0, 0, 0), (0, 1, 0), fov_y=40),
                clshade.Camera.orthographic((0.3, 0.5, 5), (0, 0, 0), (0, 1, 0), height=3.6)):
        scene = A.scene_of(shapes, [clshade.Material()] * 3, [clshade.PointLight((3, 4, 5))], cam)
        _, gb = reference.render(scene, 96, 72)
        problems += A.gbuffer_problems(gb, A.cast(shapes, cam, 96, 72), shapes, cam)
    return problems


def test_the_reference_rasterizes_analytic_shapes_right():
    # what the golden images (and every reference frame) rest on
    assert rasterizer_problems() == []


def golden_scene():
    """Small but complete: two meshes, a point light with attenuation, a spotlight, a directional light."""
    objs = [
        clshade.Object(shapes.sphere(0.9, 24, 12),
                       clshade.Material(ambient=(0.2, 0.05, 0.05), diffuse=(0.8, 0.2, 0.2), shininess=60),
                       translation((-0.9, 0, 0))),
        clshade.Object(shapes.torus(0.6, 0.25, 32, 16),
                       clshade.Material(ambient=(0.05, 0.05, 0.2), diffuse=(0.3, 0.4, 0.9), specular=(0.8, 0.8, 0.8),
                                        shininess=20),
                       translation((0.9, 0, 0)) @ rotation(60, (1, 0, 0))),
    ]
    lights = [
        clshade.PointLight((2, 3, 4), ambient=(0.1, 0.1, 0.1), diffuse=(0.8, 0.8, 0.8), attenuation=(1, 0.05, 0.01)),
        clshade.SpotLight((0, 3, 1), direction=(0, -1, -0.3), cutoff=35, exponent=4, ambient=(0, 0, 0),
                          diffuse=(0.4, 0.4, 0.2), specular=(0.3, 0.3, 0.3)),
        clshade.PointLight((-1, 0.5, 0.5, 0), ambient=(0, 0, 0), diffuse=(0.2, 0.2, 0.3), specular=(0, 0, 0)),
    ]
    cam = clshade.Camera.look_at((0, 1.0, 4.0), (0, 0, 0), (0, 1, 0), fov_y=45)
    return clshade.Scene(objs, lights, cam, background=(0.1, 0.1, 0.12, 1))


@pytest.mark.parametrize("shading", clshade.SHADINGS)
@pytest.mark.parametrize("specular", ["blinn", "phong"])
def test_frame_matches_reference_frame(renderer, shading, specular):
    scene = golden_scene()
    frame = renderer.render(scene, 96, 72, shading=shading, specular=specular)
    want, gb = reference.render(scene, 96, 72, shading=shading, specular=specular)
    assert frame.color.shape == (72, 96, 4) and frame.color.dtype == np.float32
    assert np.all(np.isfinite(frame.color))
    np.testing.assert_array_equal(frame.gbuffer.face_id, gb.face_id)
    diff = np.abs(frame.color - want)
    if shading == "toon":
        # pixels whose L.N sits on a band edge may round either way in float32
        assert np.mean(diff.max(axis=-1) > 1e-5) < 0.002
        diff = np.sort(diff.reshape(-1))[: int(diff.size * 0.998)]
    assert diff.max() <= 1e-5


def test_background_and_alpha(renderer):
    m = clshade.Material(diffuse=(1, 1, 1, 0.5))
    scene = simple_scene(material=m, background=(0.25, 0.5, 0.75, 1.0))
    frame = renderer.render(scene, 40, 30)
    empty = ~frame.gbuffer.covered
    assert empty.any() and (~empty).any()
    assert np.all(frame.color[empty] == np.float32([0.25, 0.5, 0.75, 1.0]))
    assert np.all(frame.color[~empty][:, 3] == np.float32(0.5))


def test_lecture_linear_interpolation_example(renderer):
    # x = b/(a+b) v1 + a/(a+b) v2 with a = 60, b = 40: red 0.1 and 0.15 give 0.13.
    a, b = 60.0, 40.0
    colors = [[0.1, 0.4, 0.2, 1.0], [0.15, 0.3, 0.5, 1.0], [9.0, 9.0, 9.0, 1.0]]
    got = renderer.interpolate_colors([0], [[b / (a + b), a / (a + b), 0.0]], [[0, 1, 2]], colors)
    np.testing.assert_allclose(got[0], [0.13, 0.34, 0.38, 1.0], atol=1e-7)


def test_gouraud_interpolates_vertex_colours_exactly(renderer):
    # Gouraud's pixel colour is the barycentric blend of the per-vertex lighting
    # (same kernel), so it can be recomputed from the G-buffer and shade_points.
    scene = simple_scene(mesh=shapes.sphere(1.0, 12, 6))
    frame = renderer.render(scene, 48, 48, shading="gouraud")
    from clshade.geometry import eye_space_geometry
    geom = eye_space_geometry(scene)
    lights_eye = [reference._to_eye(light, scene.camera.view) for light in scene.lights]
    vcol = renderer.shade_points(geom.vertices, geom.vertex_normals, geom.materials[0], lights_eye)
    cov = frame.gbuffer.covered
    corners = geom.faces[frame.gbuffer.face_id[cov]]
    blend = np.einsum("ni,nij->nj", frame.gbuffer.barycentric[cov].astype(np.float64), vcol[corners])
    np.testing.assert_allclose(frame.color[cov], blend, atol=2e-6)


def test_flat_is_constant_per_face(renderer):
    frame = renderer.render(simple_scene(mesh=shapes.sphere(1.0, 10, 5)), 64, 64, shading="flat")
    fid = frame.gbuffer.face_id
    for f in np.unique(fid[fid >= 0]):
        colours = frame.color[fid == f]
        assert np.all(colours == colours[0])


@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_golden_image(renderer, shading):
    path = GOLDEN / f"{shading}.png"
    scene = golden_scene()
    if REGEN:
        problems = rasterizer_problems()
        assert not problems, f"not regenerating golden images from a wrong rasterizer: {problems}"
        GOLDEN.mkdir(exist_ok=True)
        color, _ = reference.render(scene, 96, 96, shading=shading)
        img = np.floor(np.clip(color, 0, 1) * 255 + 0.5).astype(np.uint8)
        Image.fromarray(img, mode="RGBA").save(path)
    golden = np.asarray(Image.open(path).convert("RGBA")).astype(int)
    got = renderer.render(scene, 96, 96, shading=shading).to_uint8(encoding="linear").astype(int)
    diff = np.abs(got - golden)
    # float32 vs float64 may round a channel to the neighbouring 8-bit step;
    # toon band edges may flip a few pixels, each by at most one band step of
    # one light: 0.25 (the lecture table's spacing) times kd Id, at most
    # 0.25 * 0.9 * 0.8 * 255 = 46 steps, plus the rounding step.
    if shading == "toon":
        step = 0.25 * max(max(o.material.diffuse[:3]) for o in scene.objects) \
            * max(max(light.diffuse[:3]) for light in scene.lights) * 255
        assert diff.max() <= step + 1
    else:
        assert diff.max() <= 1
    assert np.mean(diff.max(axis=-1) > 1) <= 0.002


def test_frame_bookkeeping_and_png(renderer, tmp_path):
    frame = renderer.render(simple_scene(), 32, 24, shading="phong")
    assert set(frame.timings) >= {"raster", "upload", "shade", "download", "total", "kernel"}
    assert all(t >= 0 for t in frame.timings.values())
    assert frame.timings["total"] >= frame.timings["raster"] + frame.timings["shade"]
    u8 = frame.to_uint8()
    assert u8.dtype == np.uint8 and u8.shape == (24, 32, 4)
    frame.save(tmp_path / "f.png")
    back = np.asarray(Image.open(tmp_path / "f.png"))
    np.testing.assert_array_equal(back, u8)


@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_double_precision_frame(renderer, shading):
    scene = golden_scene()
    frame = renderer.render(scene, 48, 36, shading=shading, precision="double")
    want, _ = reference.render(scene, 48, 36, shading=shading)
    assert frame.color.dtype == np.float64
    np.testing.assert_allclose(frame.color, want, atol=1e-9, rtol=0)


def test_program_variants_are_built_once(renderer):
    scene = simple_scene()
    renderer.render(scene, 16, 16, shading="phong", specular="phong")
    before = renderer.programs.builds
    for _ in range(3):
        frame = renderer.render(scene, 16, 16, shading="phong", specular="phong")
    assert renderer.programs.builds == before
    assert frame.timings["build"] < 0.05


@pytest.mark.parametrize("shading", clshade.SHADINGS)
def test_simd_and_scalar_kernels_agree(renderer, shading):
    # CPU devices shade 8 points per work-item (VW=8), GPUs and small or
    # double-precision point sets 1: both builds of the one model must agree.
    scene = golden_scene()
    simd = renderer.render(scene, 72, 40, shading=shading)
    scalar = clshade.Renderer(renderer.device, vector_width=1).render(scene, 72, 40, shading=shading)
    assert np.max(np.abs(simd.color - scalar.color)) <= 2e-6


def test_relighting_a_gbuffer_equals_a_full_render(renderer):
    scene = golden_scene()
    first = renderer.render(scene, 64, 48)
    moved = clshade.Scene(scene.objects, [clshade.PointLight((-2, 1, 3), diffuse=(0.3, 0.9, 0.3))], scene.camera,
                          scene.background)
    relit = renderer.render(moved, 64, 48, gbuffer=first.gbuffer)
    full = renderer.render(moved, 64, 48)
    assert relit.gbuffer is first.gbuffer and relit.timings["raster"] < full.timings["raster"]
    assert np.array_equal(relit.color, full.color)
    # a changed material too: the relit frame takes the new one (and differs from the first)
    torus = scene.objects[1]
    gold = clshade.Material(ambient=(0.25, 0.2, 0.07), diffuse=(0.75, 0.6, 0.23, 0.6), specular=(0.6, 0.55, 0.37),
                            shininess=51.2)
    remade = clshade.Scene([scene.objects[0], clshade.Object(torus.mesh, gold, torus.model)], moved.lights,
                           scene.camera, scene.background)
    relit = renderer.render(remade, 64, 48, gbuffer=first.gbuffer)
    assert np.array_equal(relit.color, renderer.render(remade, 64, 48).color)
    on_torus = first.gbuffer.material_id == 1
    assert np.all(relit.color[on_torus][:, 3] == np.float32(0.6))
    assert np.all(np.abs(relit.color[on_torus] - full.color[on_torus]).max(axis=-1) > 1e-3)
    with pytest.raises(clshade.ValidationError, match="gbuffer"):
        renderer.render(moved, 32, 48, gbuffer=first.gbuffer)
