"""Shadows: host shadow maps looked up by the lighting function, against the
float64 reference's exact ray cast (clshade.reference.ray_visibility).

A pixel's state from a frame: its visibility from the light is
(shadowed - ambient) / (unshadowed - ambient) on a floor whose material has
no specular, and it counts as lit above 1/2.  Pixels are compared away from
the shadow's edge: where the ray cast gives the same answer at all 3x3
neighbours.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import clshade
from clshade import abi, reference, shadows, shapes, transforms
from clshade.errors import ValidationError
from clshade.target import Target
from clshade.geometry import eye_space_geometry

W, H = 96, 72
FLOOR = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.8, 0.8, 0.8), specular=(0, 0, 0))
AMBIENT = (0.2, 0.2, 0.2)
FLOOR_AMBIENT = 0.1 * 0.2          # ka * Ia, red channel
SPHERE = shapes.sphere(1.0, 24, 12)
PLANE = shapes.plane(10.0)
CAMERA = clshade.Camera.look_at(eye=(0, 5, 9), at=(0, 0.5, 0), up=(0, 1, 0))
SPOT = clshade.SpotLight((1, 6, 1), direction=(-0.15, -1, -0.15), cutoff=35, ambient=AMBIENT)
POINT = clshade.PointLight((1.5, 5, 0.5), ambient=AMBIENT)


@pytest.fixture(scope="module")
def renderer():
    return clshade.Renderer()


def scene(light, objects=None, camera=CAMERA):
    if objects is None:
        objects = [clshade.Object(SPHERE, clshade.Material(), model=transforms.translation((0, 1.5, 0))),
                   clshade.Object(PLANE, FLOOR)]
    return clshade.Scene(objects=objects, lights=[light], camera=camera)


def on(light, **kw):
    return dataclasses.replace(light, shadows=True, **kw)


def compare(renderer, light, objects=None, floor_index=1, shading="phong", camera=CAMERA, **render_kw):
    """(misclassified interior floor pixels, floor pixels the light reaches,
    reference-shadowed pixels, clshade-shadowed pixels, visibility (H, W), frame)."""
    lit_scene = scene(on(light), objects, camera)
    fs = renderer.render(lit_scene, W, H, shading=shading, **render_kw)
    fu = renderer.render(scene(light, objects, camera), W, H, shading=shading, gbuffer=fs.gbuffer)
    assert np.isfinite(fs.color).all()
    gb = fs.gbuffer
    cs, cu = fs.color[..., 0].astype(np.float64), fu.color[..., 0].astype(np.float64)
    reach = (gb.material_id == floor_index) & (cu - FLOOR_AMBIENT > 1e-3)
    vis = np.ones((H, W))
    vis[reach] = (cs[reach] - FLOOR_AMBIENT) / (cu[reach] - FLOOR_AMBIENT)
    geom = eye_space_geometry(lit_scene)
    eye_light = reference._to_eye(on(light), lit_scene.camera.view)
    ref = np.ones((H, W), bool)
    ref[reach] = reference.ray_visibility(gb.position.astype(np.float64)[reach], eye_light,
                                          geom.vertices[geom.faces])
    pad = np.pad(ref, 1, mode="edge")
    interior = reach.copy()
    for dy in range(3):
        for dx in range(3):
            interior &= pad[dy:dy + H, dx:dx + W] == ref
    mine = vis > 0.5
    bad = interior & (mine != ref)
    return int(bad.sum()), int(reach.sum()), int((reach & ~ref).sum()), int((reach & ~mine).sum()), vis, fs


@pytest.mark.parametrize("light, kind", [(SPOT, "spot 2048²"), (POINT, "point cube 6×2048²")])
def test_sphere_over_plane_matches_the_ray_cast(renderer, light, kind):
    bad, reach, ref_shadowed, mine_shadowed, _, frame = compare(renderer, light)
    assert f"shadows: on (1 light; {kind}; pcf3)" in frame.plan.explain()
    assert "SHADOWS" in frame.plan.defines
    assert ref_shadowed > 100, "the scene must have a shadow on the floor"
    assert abs(mine_shadowed - ref_shadowed) < 0.2 * ref_shadowed
    assert bad <= 0.005 * reach, f"{bad} of {reach} floor pixels misclassified"


@pytest.mark.parametrize("size, filt", [(256, "none"), (512, "pcf5")])
def test_small_maps_and_filters_stay_close(renderer, size, filt):
    bad, reach, ref_shadowed, _, _, _ = compare(renderer, SPOT, shadow_map=size, shadow_filter=filt)
    assert ref_shadowed > 100
    assert bad <= 0.01 * reach


def test_no_shadow_scene_is_todays_variant_and_image(renderer):
    """A scene whose lights cast no shadows builds without SHADOWS (the
    variant of before shadows: the same defines as its shadowed twin less
    SHADOWS) and makes no map; so does one whose only shadow-casting light
    the plan drops, and its image is bit for bit the same."""
    made = renderer.shadow_maps.made
    plain = renderer.render(scene(SPOT), W, H)
    assert "SHADOWS" not in plain.plan.defines
    assert "shadows: off (no light casts shadows)" in plain.plan.explain()
    shadowed_plan = renderer.plan(scene(on(SPOT)), W, H)
    assert tuple(d for d in shadowed_plan.defines if d != "SHADOWS") == plain.plan.defines
    # a spot aimed away from everything visible is dropped, and its shadows with it
    away = clshade.SpotLight((1, 20, 1), direction=(0, 1, 0), cutoff=20, ambient=AMBIENT)
    two = lambda a: clshade.Scene(scene(SPOT).objects, [SPOT, a], CAMERA)     # noqa: E731
    a = renderer.render(two(away), W, H)
    b = renderer.render(two(on(away)), W, H)
    assert "SHADOWS" not in b.plan.defines and b.plan.defines == a.plan.defines
    assert np.array_equal(a.color, b.color)
    assert renderer.shadow_maps.made == made


def test_shadowed_lights_stay_out_of_the_tiles(renderer):
    """Tiled shading culls range-limited lights per tile; one that casts
    shadows stays in the main loop (where the lookups are), and tiled and
    brute-force frames agree."""
    lights = [clshade.PointLight((x, 0.3, z), range=1.5, diffuse=(0.2, 0.2, 0.2), ambient=(0, 0, 0))
              for x in np.linspace(-4, 4, 6) for z in np.linspace(-4, 4, 6)]
    lights.append(clshade.PointLight((1.5, 5, 0.5), range=20.0, ambient=AMBIENT, shadows=True))
    sc = clshade.Scene(scene(SPOT).objects, lights, CAMERA)
    tiled = renderer.render(sc, W, H, tiled=True, shadow_map=256)
    brute = renderer.render(sc, W, H, tiled=False, shadow_map=256, gbuffer=tiled.gbuffer)
    assert tiled.plan.tiled and lights[-1] in tiled.plan.lights and lights[-1] not in tiled.plan.tile_lights
    assert np.abs(tiled.color - brute.color).max() <= 1e-6


@pytest.mark.parametrize("light", [
    clshade.SpotLight((0.5, 4, 0.3), direction=(0, -1, 0), cutoff=50, ambient=AMBIENT),
    clshade.PointLight((0.5, 3, 0.3), ambient=AMBIENT),
    clshade.PointLight((1, 1, 0.3, 0), ambient=AMBIENT),            # directional, 45 degrees
    clshade.PointLight((1, 0.12, 0, 0), ambient=AMBIENT),            # directional, grazing (83 degrees)
])
@pytest.mark.parametrize("filt", ["none", "pcf5"])
def test_a_lit_plane_has_no_acne(renderer, light, filt):
    """A plane facing the light, nothing between: every pixel fully lit, to
    the colour of the frame without shadows."""
    # a box under the floor keeps the floor in the map (it stands between the light and the box:
    # shadows.left_out_faces would leave out a floor with nothing behind it)
    objects = [clshade.Object(shapes.plane(10.0, 4), FLOOR),
               clshade.Object(shapes.cube(1.0), model=transforms.translation((0, -2, 0)))]
    sc = scene(on(light), objects)
    planes = shadows.flat_planes(sc.objects, shadows.world_geometry(sc.objects))
    spheres = shadows.world_spheres(sc.objects)
    spec = shadows.spec_of(sc.lights[0])
    left_out = shadows.left_out_faces(sc.objects, sc.lights[0], spheres, shadows._faces(
        sc.lights[0], spec, spheres, spheres), planes)
    assert left_out is None or not left_out[:objects[0].mesh.n_faces].any()
    fs = renderer.render(sc, W, H, shadow_filter=filt, shadow_map=512)
    fu = renderer.render(scene(light, objects), W, H, gbuffer=fs.gbuffer)
    covered = fs.gbuffer.covered
    assert covered.sum() > 1000
    acne = covered & (np.abs(fs.color[..., 0] - fu.color[..., 0]) > 1e-6)
    assert acne.sum() == 0


def test_a_thin_wall_casts_its_whole_shadow(renderer):
    """A wall 0.02 thick standing on the floor: no light leaks under or
    through it beyond one texel (no peter-panning gap)."""
    size = 512
    wall = clshade.Object(shapes.cube(1.0), clshade.Material(),
                          model=transforms.translation((0, 0.75, 0)) @ np.diag([3.0, 1.5, 0.02, 1.0]))
    objects = [wall, clshade.Object(PLANE, FLOOR)]
    light = clshade.PointLight((0, 2, -1, 0), ambient=AMBIENT)         # directional, from -z above
    bad, reach, ref_shadowed, _, vis, frame = compare(renderer, light, objects, shadow_map=size)
    assert ref_shadowed > 50
    assert bad <= 0.005 * reach
    # every pixel the ray cast shadows lies behind the wall; the frame must shadow it too unless it is
    # within one texel of the wall's foot (the map's texel is the fitted box over its size)
    gb = frame.gbuffer
    world = np.linalg.inv(CAMERA.view)
    pos = gb.position.astype(np.float64) @ world[:3, :3].T + world[:3, 3]
    geom = eye_space_geometry(scene(on(light), objects))
    ref = np.ones((H, W), bool)
    floor = gb.material_id == 1
    ref[floor] = reference.ray_visibility(gb.position.astype(np.float64)[floor],
                                          reference._to_eye(on(light), CAMERA.view), geom.vertices[geom.faces])
    leak = floor & ~ref & (vis > 0.5)
    texel = 2 * 6.0 / size          # the fitted box is at most 6 world units across
    assert leak.sum() == 0 or np.abs(pos[leak, 2] - 0.01).max() <= texel + 0.05   # 0.05: a pixel's footprint


def test_light_inside_an_object_shadows_everything_outside(renderer):
    """A point light inside a closed sphere: the floor is in its shadow
    everywhere, finite, as the ray cast says."""
    light = clshade.PointLight((0, 1.5, 0), ambient=AMBIENT)
    bad, reach, ref_shadowed, mine_shadowed, vis, frame = compare(renderer, light)
    assert ref_shadowed == reach > 1000
    assert mine_shadowed == reach and bad == 0


def test_a_point_light_on_a_cube_map_seam(renderer):
    """The sphere's shadow falls across the seam of two cube faces (the
    floor points 45 degrees from the light's -y axis)."""
    light = clshade.PointLight((0, 3, 0), ambient=AMBIENT)
    objects = [clshade.Object(SPHERE, clshade.Material(),
                              model=transforms.translation((1.5, 1.5, 0)) @ np.diag([0.6, 0.6, 0.6, 1.0])),
               clshade.Object(PLANE, FLOOR)]
    camera = clshade.Camera.look_at(eye=(3, 6, 5), at=(3, 0, 0), up=(0, 1, 0))
    bad, reach, ref_shadowed, _, _, frame = compare(renderer, light, objects, camera=camera)
    assert frame.plan.shadows[0].kind == "cube"
    assert ref_shadowed > 50
    assert bad <= 0.005 * reach


def test_a_spot_wider_than_a_map_gets_a_cube(renderer):
    """A 75-degree cone is wider than one perspective map can hold: the plan
    gives it a cube map, and its shadow still matches the ray cast."""
    light = clshade.SpotLight((1, 6, 1), direction=(-0.15, -1, -0.15), cutoff=75, ambient=AMBIENT)
    bad, reach, ref_shadowed, _, _, frame = compare(renderer, light, shadow_map=512)
    assert "spot cube 6×512²" in frame.plan.feature("shadows").reason
    assert ref_shadowed > 100
    assert bad <= 0.005 * reach


@pytest.mark.parametrize("shading", ["flat", "gouraud"])
def test_flat_and_gouraud_shadow_where_they_light(renderer, shading):
    """Flat and Gouraud look the shadow up per face and per vertex: their
    frames agree with the float64 reference frame (ray-cast visibility at the
    same points) except near the shadow's edge."""
    light = on(POINT)
    objects = [clshade.Object(SPHERE, clshade.Material(), model=transforms.translation((0, 1.5, 0))),
               clshade.Object(shapes.plane(10.0, 24), FLOOR)]
    sc = scene(light, objects)
    frame = renderer.render(sc, W, H, shading=shading)
    ref, _ = reference.render(sc, W, H, shading=shading)
    differs = (np.abs(frame.color.astype(np.float64) - ref).max(axis=-1) > 1e-3).mean()
    assert np.isfinite(frame.color).all()
    # and the shadow is there: the unshadowed frame differs on many more pixels
    plain = renderer.render(scene(POINT, objects), W, H, shading=shading)
    plain_differs = (np.abs(plain.color.astype(np.float64) - ref).max(axis=-1) > 1e-3).mean()
    assert plain_differs > 0.03
    assert differs < 0.1 * plain_differs


def test_uber_kernel_agrees_with_the_specialised_one(renderer):
    sc = clshade.Scene([clshade.Object(SPHERE, clshade.Material(), model=transforms.translation((0, 1.5, 0))),
                        clshade.Object(PLANE, FLOOR)], [on(SPOT), on(POINT), clshade.PointLight((0, 1, 1, 0))],
                       CAMERA)
    a = renderer.render(sc, W, H, shadow_map=512)
    b = renderer.render(sc, W, H, shadow_map=512, specialize=False, gbuffer=a.gbuffer)
    assert "SHADOWS" in b.plan.defines
    assert np.abs(a.color - b.color).max() <= 1e-6


def test_maps_are_remade_only_when_geometry_or_light_moves(renderer):
    cache = renderer.shadow_maps
    sc = scene(on(SPOT))
    first = renderer.render(sc, W, H, shadow_map=256)
    made = cache.made
    renderer.render(sc, W, H, shadow_map=256)                                # same scene
    renderer.render(sc, W, H, shadow_map=256, gbuffer=first.gbuffer)         # relit G-buffer
    renderer.render(sc, W, H, shadow_map=256, shading="gouraud")             # another mode
    renderer.render(sc, W, H, shadow_map=256, shadow_filter="pcf5")          # another filter
    brighter = dataclasses.replace(on(SPOT), diffuse=(0.5, 0.5, 0.5))
    renderer.render(scene(brighter), W, H, shadow_map=256, gbuffer=first.gbuffer)   # new colours only
    assert cache.made == made
    moved = dataclasses.replace(on(SPOT), position=(1.2, 6, 1))
    renderer.render(scene(moved), W, H, shadow_map=256, gbuffer=first.gbuffer)
    assert cache.made == made + 1
    objects = [clshade.Object(SPHERE, clshade.Material(), model=transforms.translation((0, 1.4, 0))),
               clshade.Object(PLANE, FLOOR)]
    renderer.render(scene(on(SPOT), objects), W, H, shadow_map=256)
    assert cache.made == made + 2


def test_ray_visibility_simple_cases():
    tri = np.array([[[-1.0, 1.0, -1.0], [1.0, 1.0, -1.0], [0.0, 1.0, 1.0]]])       # a triangle at y = 1
    points = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    above = clshade.PointLight((0, 3, 0))
    assert reference.ray_visibility(points, above, tri).tolist() == [False, True, True]
    assert reference.ray_visibility(points, clshade.PointLight((0, 1, 0, 0)), tri).tolist() == [False, True, True]
    below_tri = clshade.PointLight((0, 0.5, 0))        # between the point and the triangle: lit
    assert reference.ray_visibility(points[:1], below_tri, tri).tolist() == [True]


@pytest.mark.parametrize("kwargs, message", [
    ({"shadows": "yes"}, "shadows: expected true or false"),
    ({"shadow_map": 1000}, "shadow_map: expected a power of two in [16, 8192]"),
    ({"shadow_map": 8}, "shadow_map: expected a power of two"),
    ({"shadow_filter": "pcf4"}, "shadow_filter: expected one of 'none', 'pcf3', 'pcf5'"),
    ({"shadow_filter": ["pcf3"]}, "shadow_filter: expected one of 'none', 'pcf3', 'pcf5'"),    # unhashable
])
def test_bad_light_settings_name_the_argument(kwargs, message):
    with pytest.raises(ValidationError, match=message.replace("[", r"\[").replace("]", r"\]")):
        clshade.PointLight((0, 1, 0), **kwargs)
    with pytest.raises(ValidationError, match=message.split(":")[0]):
        clshade.SpotLight((0, 1, 0), (0, -1, 0), 30, **kwargs)


def test_a_scene_of_zero_extent_casts_its_shadows_without_dividing_by_zero(renderer):
    """Every vertex at one point: the directional map's half-height came out 0
    and its orthographic projection divided by it (ZeroDivisionError)."""
    point = clshade.Mesh(np.zeros((3, 3)), [[0, 1, 2]])
    cam = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0))
    for light in (clshade.PointLight((0, 0, 1, 0), shadows=True), clshade.PointLight((0, 1, 2), shadows=True),
                  clshade.SpotLight((0, 1, 2), (0, -1, -2), 30, shadows=True)):
        frame = renderer.render(clshade.Scene([clshade.Object(point)], [light], cam), 32, 24)
        assert np.all(frame.color[..., :3] == 0.0) and np.all(frame.color[..., 3] == 1.0)     # background


def test_bad_render_settings_fail_before_any_kernel(renderer):
    builds = renderer.programs.builds
    with pytest.raises(ValidationError, match="shadow_map: expected a power of two"):
        renderer.render(scene(on(SPOT)), W, H, shadow_map=3000)
    with pytest.raises(ValidationError, match="shadow_filter: expected one of"):
        renderer.render(scene(on(SPOT)), W, H, shadow_filter="soft")
    assert renderer.programs.builds == builds


def test_scene_file_and_command_line(tmp_path):
    from clshade import cli, scenefile
    text = """
[camera]
eye = [0, 5, 9]
at = [0, 0.5, 0]
up = [0, 1, 0]
[[objects]]
mesh = "sphere"
translate = [0, 1.5, 0]
[[objects]]
mesh = "plane"
args = { size = 10.0 }
[[lights]]
type = "spot"
position = [1, 6, 1]
direction = [-0.15, -1, -0.15]
cutoff = 35
shadows = true
shadow_map = 512
shadow_filter = "pcf5"
[[lights]]
type = "directional"
direction = [0, -1, -1]
"""
    path = tmp_path / "s.toml"
    path.write_text(text)
    sf = scenefile.load(path)
    spot, sun = sf.scene.lights
    assert (spot.shadows, spot.shadow_map, spot.shadow_filter) == (True, 512, "pcf5") and not sun.shadows
    back = scenefile.load(scenefile.save(sf, tmp_path / "copy.toml"))
    assert back.scene.lights[0] == spot
    for bad, message in (("shadows = 1", "lights[0].shadows: expected true or false"),
                         ("shadow_map = 100", "lights[0].shadow_map: expected a power of two"),
                         ('shadow_filter = "box"', "lights[0].shadow_filter: expected one of")):
        path.write_text(text.replace("shadows = true", bad) if "shadows" in bad and "=" in bad and
                        bad.startswith("shadows") else text.replace(
                            "shadow_map = 512" if "map" in bad else 'shadow_filter = "pcf5"', bad))
        with pytest.raises(ValidationError, match=message.replace("[", r"\[").replace("]", r"\]")):
            scenefile.load(path)
    path.write_text(text.replace("shadows = true\n", ""))
    out = tmp_path / "a.png"
    assert cli.main(["render", str(path), "-o", str(out), "--size", "64x48", "--shadows",
                     "--shadow-map", "256"]) == 0
    assert out.is_file()
    assert cli.main(["render", str(path), "-o", str(out), "--size", "64x48", "--shadow-map", "100"]) == 2


def test_scalar_and_double_builds_agree(renderer):
    """The 8-wide lookups (one lane at a time) and the scalar build (GPUs,
    vector_width=1) give the same frame; double precision the same shadows."""
    sc = scene(on(SPOT))
    wide = renderer.render(sc, W, H, shadow_map=512)
    scalar = clshade.Renderer(vector_width=1).render(sc, W, H, shadow_map=512, gbuffer=wide.gbuffer)
    assert np.abs(wide.color - scalar.color).max() <= 2e-6
    if renderer.programs.supports_double():
        double = renderer.render(sc, W, H, shadow_map=512, precision="double")
        assert np.isfinite(double.color).all()
        assert (np.abs(double.color - wide.color).max(axis=-1) > 1e-3).mean() < 0.005


@pytest.mark.parametrize("perspective", [True, False])
def test_window_depth_back_to_distance(perspective):
    """The rasterizer's float32 window depth, made linear, is the distance
    along the map's axis within float32's resolution of window depth."""
    n, f = 0.05, 20.0
    proj = transforms.perspective(60, 1, n, f) if perspective else transforms.orthographic(1, 1, n, f)
    d = np.array([0.1, 1.0, 5.0, 19.9])
    clip = proj @ np.stack([np.zeros(4), np.zeros(4), -d, np.ones(4)])
    window = ((clip[2] / clip[3] + 1) / 2).astype(np.float32)
    face = shadows._Face(np.eye(4), proj, n, f, perspective)
    got = shadows.linear_depth(window, np.array([True, True, True, False]), face)
    assert got.dtype == np.float32
    assert np.allclose(got[:3], d[:3], rtol=2e-5 if perspective else 1e-6, atol=1e-6)
    assert got[3] == np.float32(1e30)


def _map_parts(sc, size=256):
    objects, light = sc.objects, sc.lights[0]
    geometry = shadows.world_geometry(objects)
    spheres = shadows.world_spheres(objects)
    faces = shadows._faces(light, shadows.spec_of(light, size), spheres, spheres)
    left_out = shadows.left_out_faces(objects, light, spheres, faces, shadows.flat_planes(objects, geometry))
    return geometry, faces, left_out


@pytest.mark.parametrize("light", [SPOT, POINT, clshade.PointLight((1, 2, 0.3, 0))])
def test_maps_leave_out_what_casts_no_shadow(light):
    """Left out of a sphere-over-floor map: the sphere's faces turned away
    from the light (about half) and the floor (nothing lies behind it).  The
    map is the same wherever it holds the sphere, and empty where it held
    only the floor; the numpy and the compiled rasterizer make the same map."""
    sc = scene(on(light))
    geometry, faces, left_out = _map_parts(sc)
    n_sphere = SPHERE.n_faces
    assert left_out[n_sphere:].all()
    assert 0.4 < left_out[:n_sphere].mean() < 0.7
    full = shadows.render_map(geometry, faces, 256, "numpy")
    culled = shadows.render_map(geometry, faces, 256, "numba", left_out)
    assert np.array_equal(culled, shadows.render_map(geometry, faces, 256, "numpy", left_out))
    sphere_only = dataclasses.replace(geometry, hidden_faces=np.arange(geometry.n_faces) >= n_sphere)
    held = shadows.render_map(sphere_only, faces, 256, "numpy", sphere_only.hidden_faces) < abi.SHADOW_FAR
    assert held.sum() > 500
    assert np.array_equal(culled[held], full[held])
    assert np.all(culled[~held] == np.float32(abi.SHADOW_FAR)) and (full[~held] < abi.SHADOW_FAR).any()


def test_what_may_lie_behind_stays_in_the_map():
    """The floor stays when something lies below it or the light is under
    it; a sphere round the light keeps all its faces."""
    below = [clshade.Object(SPHERE, model=transforms.translation((0, 1.5, 0))), clshade.Object(PLANE, FLOOR),
             clshade.Object(SPHERE, model=transforms.translation((2, -1.5, 0)))]
    _, _, left_out = _map_parts(scene(on(SPOT), below))
    assert not left_out[SPHERE.n_faces:SPHERE.n_faces + PLANE.n_faces].any()
    under = clshade.PointLight((0.5, -3, 0.2), ambient=AMBIENT)
    _, _, left_out = _map_parts(scene(on(under)))
    assert not left_out[SPHERE.n_faces:].any()
    inside = clshade.PointLight((0, 1.5, 0), ambient=AMBIENT)
    _, _, left_out = _map_parts(scene(on(inside)))
    assert not left_out[:SPHERE.n_faces].any() and left_out[SPHERE.n_faces:].all()


def test_a_moving_light_reuses_the_memory_of_old_maps():
    """A moving light keeps its current and its last map (SLOT_MAPS); the
    one before is evicted before the next is made, which takes its memory
    unless something still holds it.  Another light's map stays."""
    cache = shadows.ShadowCache()
    sc = scene(on(SPOT))
    spec = shadows.spec_of(sc.lights[0], 128)
    spheres = shadows.world_spheres(sc.objects)

    def make(position, slot):
        light = dataclasses.replace(sc.lights[0], position=position)
        return cache._map(sc.objects, light, spec, shadows._faces(light, spec, spheres, spheres), "numba", spheres,
                          slot)[0]
    addresses = [make((2, 6, 0), 1).__array_interface__["data"][0]]       # the other light's
    kept = None
    for x in (1.0, 1.1, 1.2, 1.3):
        depth = make((x, 6, 1), 0)
        addresses.append(depth.__array_interface__["data"][0])
        if x == 1.1:
            kept = depth          # a frame still holding its map: that memory is not taken
        del depth
    assert cache.made == 5
    a, b, c, d = addresses[1:]
    assert c == a != b                  # the first map, evicted and held by nobody, is taken again
    assert d not in (b, c)              # the second is held, the third is in the cache
    assert kept.__array_interface__["data"][0] == b
    make((2, 6, 0), 1)
    make((1.3, 6, 1), 0)
    make((1.2, 6, 1), 0)
    assert cache.made == 5              # the other light's map, and this one's last two, were kept


def _bounds_oracle(depth, shift, radius):
    """(n, n, 2): per block, the least and greatest texel of the block
    widened by radius on each side, clamped to the map (numpy, by slices)."""
    size = depth.shape[0]
    block, n = 1 << shift, size >> shift
    out = np.empty((n, n, 2), np.float32)
    for by in range(n):
        for bx in range(n):
            part = depth[max(by * block - radius, 0):min((by + 1) * block + radius, size),
                         max(bx * block - radius, 0):min((bx + 1) * block + radius, size)]
            out[by, bx] = part.min(), part.max()
    return out


@pytest.mark.parametrize("light, size", [(SPOT, 64), (POINT, 32), (clshade.PointLight((1, 2, 0.3, 0)), 16)])
def test_block_bounds_are_the_widened_blocks_least_and_greatest(light, size):
    """map_bounds from the scan's row extents equals the bounds of the whole
    map taken by slices, for every face; with whole-row extents too."""
    geometry, faces, left_out = _map_parts(scene(on(light)), size)
    extents = np.empty((len(faces), size, 2), np.int32)
    maps = shadows.render_map(geometry, faces, size, "numba", left_out, extents=extents)
    assert (maps < abi.SHADOW_FAR).any() and (maps == np.float32(abi.SHADOW_FAR)).any()
    n = size >> shadows.BOUNDS_SHIFT
    for rows in (extents, np.tile(np.array([0, size - 1], np.int32), (len(faces), size, 1))):
        got = np.full((len(faces), n, n, 2), np.nan, np.float32)
        assert shadows.map_bounds(maps, rows, got)
        for f in range(len(faces)):
            want = _bounds_oracle(maps[f], shadows.BOUNDS_SHIFT, shadows.BOUNDS_RADIUS)
            assert np.array_equal(got[f], want), f


@pytest.mark.parametrize("light", [SPOT, POINT, clshade.PointLight((0.5, 0.8, 1.0, 0), ambient=AMBIENT)])
@pytest.mark.parametrize("filt", ["none", "pcf3", "pcf5"])
@pytest.mark.parametrize("shading, precision", [("phong", "float"), ("gouraud", "float"), ("phong", "double")])
def test_block_bounds_change_no_pixel(renderer, monkeypatch, light, filt, shading, precision):
    """The lookup's shortcut through the block bounds gives the image of
    reading every tap, bit for bit (maps made without bounds read every tap)."""
    sc = scene(on(light), camera=clshade.Camera.look_at(eye=(0, 4, 6), at=(0, 0.5, 0), up=(0, 1, 0)))
    kw = dict(shading=shading, precision=precision, shadow_map=256, shadow_filter=filt)
    first = clshade.Renderer(renderer.device)
    with_bounds = first.render(sc, 160, 120, **kw)
    assert with_bounds.plan.feature("shadows").on
    assert [entry[3] for entry in first.shadow_maps._maps.values()] == [shadows.BOUNDS_SHIFT]
    monkeypatch.setattr(shadows, "map_bounds", lambda *a: False)
    taps = clshade.Renderer(renderer.device).render(sc, 160, 120, **kw)
    shadowed = with_bounds.color[..., 0] < taps.color[..., 0].max() * 0.5
    assert shadowed.any()
    assert np.array_equal(with_bounds.color, taps.color)



@pytest.mark.parametrize("width", [8, 16])
@pytest.mark.parametrize("light", [SPOT, POINT], ids=["spot", "point"])
@pytest.mark.parametrize("shading", ["phong", "gouraud"])
def test_every_points_per_item_gives_the_scalar_shadowed_frame(renderer, width, light, shading):
    """Shadowed frames at 8 and 16 points per work-item (a spot's map looked
    up by clshade_shadow_flat's vector steps, a point light's cube map lane
    by lane) are the scalar work-items' frames within docs/design.md's 2e-6,
    on the default device's own target (on PoCL's CPU device of an AVX-512
    CPU its LLVM does not know, 16-point shadowed programs once built with
    no kernels: its any() was a library call; the kernels now OR the halves)."""
    base = Target.for_device(renderer.device)
    if base.points_per_item < width:
        pytest.skip(f"the device's target has {base.points_per_item} points per work-item")
    problem = base.replace(points_per_item=width).build_problem(renderer.device)
    if problem:
        pytest.skip(problem)
    wide = clshade.Renderer(renderer.device, target=base.replace(points_per_item=width))
    scalar = clshade.Renderer(renderer.device, target=base.replace(points_per_item=1))
    # a fine floor, so that Gouraud's vertices fall in the shadow too
    objects = [clshade.Object(SPHERE, clshade.Material(), model=transforms.translation((0, 1.5, 0))),
               clshade.Object(shapes.plane(10.0, 40), FLOOR)]
    got = wide.render(scene(on(light), objects), W, H, shading=shading, shadow_map=512)
    want = scalar.render(scene(on(light), objects), W, H, shading=shading, shadow_map=512)
    assert "SHADOWS" in got.plan.defines
    assert np.abs(got.color - want.color).max() <= 2e-6
    # about something: the shadow darkens part of the floor
    unshadowed = scalar.render(scene(light, objects), W, H, shading=shading).color
    assert ((unshadowed - want.color)[..., 0] > 0.05).sum() > 50
