"""The plan: per-scene specialisation, light culling, tiled shading, and the
uber kernel they are measured against."""
import dataclasses

import numpy as np
import pytest

import clshade
from clshade import reference, shapes
from clshade.transforms import rotation, translation

from conftest import FLOAT_TOL, simple_scene

MATTE = clshade.Material(ambient=(0.2, 0.2, 0.2), diffuse=(0.7, 0.5, 0.3), specular=(0, 0, 0))
SHINY = clshade.Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.5, 0.5, 0.6), specular=(0.8, 0.8, 0.8), shininess=30)
NO_AMBIENT = clshade.Material(ambient=(0, 0, 0), diffuse=(0.5, 0.5, 0.6), specular=(0.8, 0.8, 0.8), shininess=30)


def scene_with(directional=False, point=False, spot=False, attenuation=False, specular=True, ambient=True):
    lights = []
    if directional:
        lights.append(clshade.PointLight((0.3, 1, 1, 0), diffuse=(0.4, 0.4, 0.4)))
    if point:
        lights.append(clshade.PointLight((2, 3, 4), attenuation=(1, 0.1, 0.02) if attenuation else (2, 0, 0)))
    if spot:
        lights.append(clshade.SpotLight((0, 3, 1), (0, -1, -0.3), 35, 4, diffuse=(0.6, 0.6, 0.3),
                                        attenuation=(1, 0.05, 0) if attenuation else (1, 0, 0)))
    material = (SHINY if ambient else NO_AMBIENT) if specular else MATTE
    return simple_scene(mesh=shapes.torus(1.0, 0.4, 24, 12), material=material, lights=lights,
                        model=rotation(60, (1, 0, 0)))


_NAMES = ("directional", "point", "spot", "attenuation", "specular")
_ALL_ON = dict.fromkeys(_NAMES, True)
# every feature on, each one turned off in turn, and each light kind alone
# (the full product would build a hundred kernel variants)
FEATURE_MATRIX = [_ALL_ON] + [dict(_ALL_ON, **{name: False}) for name in _NAMES] + \
    [dict(dict.fromkeys(_NAMES, False), **{kind: True}) for kind in ("directional", "point", "spot")]


@pytest.mark.parametrize("features", FEATURE_MATRIX, ids=lambda f: "-".join(k for k, on in f.items() if on))
@pytest.mark.parametrize("specular", ["blinn", "phong"])
def test_specialised_matches_uber_kernel(renderer, features, specular):
    scene = scene_with(**features)
    for shading in clshade.SHADINGS:
        a = renderer.render(scene, 40, 32, shading=shading, specular=specular, specialize=True)
        b = renderer.render(scene, 40, 32, shading=shading, specular=specular, specialize=False)
        assert np.max(np.abs(a.color - b.color)) <= 1e-6, (shading, a.plan.defines)


def test_ambient_off_variant(renderer):
    scene = scene_with(point=True, ambient=False)
    a = renderer.render(scene, 32, 32)
    assert "NO_AMBIENT" in a.plan.defines
    b = renderer.render(scene, 32, 32, specialize=False)
    assert np.max(np.abs(a.color - b.color)) <= 1e-6


def test_no_spotlight_builds_without_the_spot_feature(renderer):
    plan = renderer.plan(scene_with(point=True, specular=False), shading="phong")
    assert "N_SPOT=0" in plan.defines and "N_POINT=1" in plan.defines
    assert "NO_SPECULAR" in plan.defines and "NO_ATTENUATION" in plan.defines
    assert not plan.feature("spot").on
    text = plan.explain()
    assert "spot: off (no SpotLight in the scene)" in text
    assert "specular: off (every material's specular is zero)" in text
    assert "attenuation: off (every positional light has kl = kq = 0" in text
    # and that variant is what the renderer builds
    frame = renderer.render(scene_with(point=True, specular=False), 16, 16)
    keys = [opts for (_, opts) in renderer.programs.variants()]
    assert any("-DN_SPOT=0" in opts and "-DNO_SPECULAR" in opts for opts in keys)
    assert frame.plan is not None and frame.plan.defines == plan.defines


def test_spot_plan_and_light_order(renderer):
    lights = [clshade.SpotLight((0, 3, 1), (0, -1, 0), 40), clshade.PointLight((1, 1, 1, 0)),
              clshade.PointLight((2, 3, 4), attenuation=(1, 0.1, 0))]
    plan = renderer.plan(simple_scene(lights=lights))
    assert [type(x).__name__ for x in plan.lights] == ["PointLight", "PointLight", "SpotLight"]
    assert plan.lights[0].directional and plan.light_ids == (1, 2, 0)
    assert plan.feature("spot").on and plan.feature("attenuation").on
    assert "N_DIR=1" in plan.defines and "N_SPOT=1" in plan.defines


def test_uber_plan_explains_itself(renderer):
    plan = renderer.plan(scene_with(point=True), specialize=False)
    assert plan.defines == ("TILE_SIZE=16",)
    assert "specialize: off" in plan.explain()


def test_specular_off_when_every_light_has_no_specular(renderer):
    scene = simple_scene(material=SHINY, lights=[clshade.PointLight((2, 3, 4), specular=(0, 0, 0))])
    plan = renderer.plan(scene)
    assert not plan.feature("specular").on
    assert plan.feature("specular").reason == "every light's specular is zero"


def test_spot_missing_every_object_is_dropped(renderer):
    # the cone points away from the only object; its ambient must stay
    away = clshade.SpotLight((0, 0, 3), (0, 0, 1), 20, 2, ambient=(0.3, 0.3, 0.3))
    keep = clshade.PointLight((2, 3, 4), ambient=(0, 0, 0))
    scene = simple_scene(lights=[keep, away])
    frame = renderer.render(scene, 40, 40)
    assert frame.plan.dropped and frame.plan.dropped[0][0] == 1
    assert "cone reaches no visible object" in frame.plan.explain()
    uber = renderer.render(scene, 40, 40, specialize=False)
    assert np.max(np.abs(frame.color - uber.color)) <= 1e-6
    want, _ = reference.render(scene, 40, 40)
    assert np.max(np.abs(frame.color - want)) <= FLOAT_TOL


def test_light_out_of_range_is_dropped(renderer):
    far = clshade.PointLight((0, 0, -20), range=5.0)           # in view, but 19 away from the sphere
    behind = clshade.PointLight((0, 0, 50), range=3.0)       # outside the view frustum (behind the camera)
    scene = simple_scene(lights=[clshade.PointLight((2, 3, 4)), far, behind])
    plan = renderer.plan(scene)
    reasons = dict(plan.dropped)
    assert "reaches no visible object" in reasons[1]
    assert "outside the view frustum" in reasons[2]
    frame = renderer.render(scene, 40, 40)
    want, _ = reference.render(scene, 40, 40)
    assert np.max(np.abs(frame.color - want)) <= FLOAT_TOL


def test_range_window_matches_reference_and_reaches_zero(renderer):
    light = clshade.PointLight((0, 0, -4), ambient=(0.5, 0.5, 0.5), range=2.0)
    pts = np.array([[0, 0, -5], [0, 0, -5.9], [0, 0, -6.0], [0, 0, -6.5], [1.9, 0, -4]])
    nrm = np.tile([0, 0, 1.0], (5, 1))
    got = renderer.shade_points(pts, nrm, SHINY, [light])
    want = reference.shade_points(pts, nrm, SHINY, [light])
    np.testing.assert_allclose(got, want, atol=FLOAT_TOL)
    # d = 1, head on (L = E = N): (ka Ia + kd Id + ks Is) = 0.05 + 0.5 + 0.8, times the
    # window (1 - (1/2)^4)^2; d >= 2: nothing at all, ambient included
    assert want[0, 0] == pytest.approx((0.05 + 0.5 + 0.8) * (15 / 16) ** 2, rel=1e-12)
    np.testing.assert_array_equal(got[2:4, :3], 0.0)


def many_lights_scene(n, seed=0):
    """A floor with a tall box on it (depth discontinuities) and n range-limited
    lights, some straddling tile edges, some spots."""
    rng = np.random.default_rng(seed)
    lights = []
    for i in range(n):
        pos = (rng.uniform(-4, 4), rng.uniform(0.05, 1.5), rng.uniform(-4, 2))
        colour = tuple(rng.uniform(0.1, 0.6, 3))
        if i % 5 == 4:
            lights.append(clshade.SpotLight(pos, (rng.uniform(-0.5, 0.5), -1, rng.uniform(-0.5, 0.5)), 40, 3,
                                            ambient=(0.01, 0.01, 0.01), diffuse=colour, specular=colour,
                                            attenuation=(1, 0.2, 0.5), range=rng.uniform(0.5, 2.5)))
        else:
            lights.append(clshade.PointLight(pos, ambient=(0.01, 0.01, 0.01), diffuse=colour, specular=colour,
                                             attenuation=(1, 0.2, 0.5), range=rng.uniform(0.3, 2.5)))
    floor = clshade.Object(shapes.plane(10.0, 4), clshade.Material(shininess=20))
    box = clshade.Object(shapes.cube(1.5), clshade.Material(diffuse=(0.3, 0.6, 0.9), shininess=40),
                         translation((0.5, 0.75, -1)))
    cam = clshade.Camera.look_at((0, 3, 6), (0, 0, -1), (0, 1, 0), fov_y=50)
    return clshade.Scene([floor, box], lights, cam)


@pytest.mark.parametrize("n", [1, 8, 100, 1000])
def test_tiled_matches_brute_force(renderer, n):
    scene = many_lights_scene(n)
    tiled = renderer.render(scene, 96, 72, tiled=True)
    brute = renderer.render(scene, 96, 72, tiled=False)
    assert tiled.plan.tiled and not brute.plan.tiled
    assert np.max(np.abs(tiled.color - brute.color)) <= 1e-6
    if n <= 100:
        want, _ = reference.render(scene, 96, 72)
        assert np.max(np.abs(tiled.color - want) / np.maximum(1, np.abs(want))) <= FLOAT_TOL


def test_plan_chooses_tiles_for_many_ranged_lights(renderer):
    many = renderer.plan(many_lights_scene(64), 96, 72)
    few = renderer.plan(many_lights_scene(4), 96, 72)
    assert many.tiled and "tiled: on" in many.explain()
    assert not few.tiled and "tiled: off" in few.explain()
    gouraud = renderer.plan(many_lights_scene(64), 96, 72, shading="gouraud")
    assert not gouraud.tiled


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_tile_lists_cover_every_light_that_reaches_a_pixel(backend):
    # Independent check of culling: for every covered pixel, every light whose
    # range sphere contains the pixel's point is in that pixel's tile list.
    from clshade import packing
    from clshade.culling import tile_light_lists
    from clshade.geometry import eye_space_geometry
    from clshade.raster import rasterize
    scene = many_lights_scene(200, seed=3)
    geom = eye_space_geometry(scene)
    gb = rasterize(geom, scene.camera.projection_matrix(96 / 72), 96, 72)
    recs = packing.pack_lights(scene.lights, scene.camera.view)
    tx, offsets, ids = tile_light_lists(gb.position_planes, gb.covered, recs, backend=backend)
    ys, xs = np.nonzero(gb.covered)
    p = gb.position[ys, xs]
    d = np.linalg.norm(p[:, None, :] - recs[None, :, :3], axis=2)
    reach = d < recs[None, :, 13]
    tiles = (ys // 16) * tx + xs // 16
    for k in range(len(ys)):
        listed = set(ids[offsets[tiles[k]]:offsets[tiles[k] + 1]].tolist())
        needed = set(np.flatnonzero(reach[k]).tolist())
        spots = {j for j in needed if recs[j, 12] != 0}
        # spot lights outside their cone may be culled; point lights never
        assert needed - spots <= listed


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_tile_boxes_match_a_loop_over_tiles(backend, dtype):
    # Partial tiles on the right and at the bottom; empty tiles have no box.
    from clshade.culling import tile_boxes
    rng = np.random.default_rng(5)
    h, w, tile = 37, 50, 16
    pos = rng.normal(size=(3, h, w)).astype(dtype)
    covered = rng.random((h, w)) < 0.3
    covered[16:32, 16:32] = False
    tx, ty, lo, hi, used = tile_boxes(pos, covered, tile, backend=backend)
    assert (tx, ty) == (4, 3)
    for t in range(tx * ty):
        y, x = divmod(t, tx)
        cov = covered[y * tile:(y + 1) * tile, x * tile:(x + 1) * tile]
        assert used[t] == cov.any()
        if cov.any():
            block = pos[:, y * tile:(y + 1) * tile, x * tile:(x + 1) * tile][:, cov]
            assert np.array_equal(lo[t], block.min(axis=1)) and np.array_equal(hi[t], block.max(axis=1))
        else:
            assert np.all(lo[t] == np.inf) and np.all(hi[t] == -np.inf)


def test_orthographic_cameras_plan_the_viewer_at_infinity(renderer):
    ortho = clshade.Camera.orthographic((0, 0, 4), (0, 0, 0), (0, 1, 0), height=3)
    for specialize in (True, False):
        plan = renderer.plan(simple_scene(camera=ortho), specialize=specialize)
        assert "VIEWER_AT_INFINITY" in plan.defines
        assert "viewer at infinity: on (orthographic camera" in plan.explain()
        persp = renderer.plan(simple_scene(), specialize=specialize)
        assert "VIEWER_AT_INFINITY" not in persp.defines
        assert "viewer at infinity: off (perspective camera" in persp.explain()


def _random_lights(rng, n):
    """n lights of every kind, some with zero colours, ranges that reach or miss
    the scene, spots aimed anywhere, some casting shadows."""
    def colour():
        return tuple(rng.choice([0.0, 0.5], 3)) if rng.random() < 0.3 else tuple(rng.random(3))
    lights = []
    for _ in range(n):
        reach = float(rng.uniform(0.1, 5)) if rng.random() < 0.6 else None
        colours = dict(ambient=colour(), diffuse=colour(), specular=colour())
        kind = rng.integers(3)
        if kind == 0:
            lights.append(clshade.PointLight(tuple(rng.uniform(-1, 1, 3)) + (0.0,), **colours))
        elif kind == 1:
            lights.append(clshade.SpotLight(tuple(rng.uniform(-8, 8, 3)), tuple(rng.uniform(-1, 1, 3)),
                                            float(rng.choice([10, 45, 90, 180])), range=reach,
                                            shadows=bool(rng.random() < 0.2), **colours))
        else:
            lights.append(clshade.PointLight(tuple(rng.uniform(-8, 8, 3)), range=reach,
                                             attenuation=(1, float(rng.choice([0, 0.1])), 0),
                                             shadows=bool(rng.random() < 0.2), **colours))
    return lights


@pytest.mark.parametrize("seed", range(6))
def test_lights_are_dropped_exactly_where_the_per_light_tests_drop_them(seed):
    # make_plan runs the per-light drop tests (_drop_reason) only on the lights its
    # whole-array tests say they may drop: each light is still kept or dropped, with
    # its reason, as the per-light tests alone decide, and the kept ones are in kernel order
    from clshade import culling, plan as plan_module
    rng = np.random.default_rng(seed)
    base = simple_scene(mesh=shapes.sphere(1.0, 16, 8), material=SHINY)
    scene = clshade.Scene(list(base.objects) * 2, _random_lights(rng, 60), base.camera)
    lights, view = scene.lights, scene.camera.view
    frustum = culling.camera_frustum(scene.camera, 1.5)
    spheres = culling.object_spheres(scene)
    visible = spheres[culling.spheres_in_frustum(spheres, frustum)]
    reach = plan_module._LightReach(plan_module._LightTable(lights), visible, frustum, view)
    expected = [(i, why) for i, lt in enumerate(lights)
                if (why := plan_module._drop_reason(lt, scene, visible, view, reach, i)) is not None]
    assert 0 < len(expected) < len(lights)
    got = plan_module.make_plan(lights, [SHINY], scene=scene, aspect=1.5, tiled=False)
    assert list(got.dropped) == expected
    kept = [i for i in range(len(lights)) if i not in dict(expected)]
    kinds = ("directional", "point", "spot")
    assert list(got.light_ids) == sorted(kept, key=lambda i: kinds.index(lights[i].kind))


MEMO_SCENES = {
    "point, shiny": scene_with(point=True),
    "point and directional, matte": scene_with(point=True, directional=True, specular=False),
    "attenuation, no ambient": scene_with(point=True, attenuation=True, ambient=False),
    "a dark light": simple_scene(lights=[clshade.PointLight((2, 3, 4)),
                                         clshade.PointLight((0, 1, 0), diffuse=(0, 0, 0), specular=(0, 0, 0))]),
    "shadows": simple_scene(lights=[clshade.PointLight((2, 3, 4), shadows=True)]),
    "orthographic": simple_scene(camera=clshade.Camera.orthographic((0, 0, 4), (0, 0, 0), (0, 1, 0), height=3.0)),
}


@pytest.mark.parametrize("name", list(MEMO_SCENES))
@pytest.mark.parametrize("kw", [dict(), dict(specialize=False), dict(shading="gouraud"), dict(shading="toon")],
                         ids=["phong", "uber", "gouraud", "toon"])
def test_kept_plans_are_the_plans_made_from_scratch(renderer, name, kw, monkeypatch):
    """Scenes without range-limited lights or spots have their plans kept
    (plan.MEMO_PLANS): a frame's plan, from the same lights and materials or
    from equal but distinct ones, is the one made from scratch for that
    scene (the memo turned off), and the second one is found kept."""
    from clshade import plan as plan_module
    scene = MEMO_SCENES[name]
    copy = clshade.Scene([clshade.Object(o.mesh, dataclasses.replace(o.material), o.model) for o in scene.objects],
                         [dataclasses.replace(lt) for lt in scene.lights], scene.camera)
    kept = renderer.plan(scene, 40, 30, **kw)
    hits = plan_module._plan_of_lights.cache_info().hits
    again = renderer.plan(copy, 40, 30, **kw)
    assert plan_module._plan_of_lights.cache_info().hits == hits + 1
    monkeypatch.setattr(plan_module, "MEMO_LIGHTS", -1)
    fresh = renderer.plan(scene, 40, 30, **kw)
    assert kept == fresh and again == fresh


def test_a_changed_light_or_material_is_planned_anew(renderer):
    """The kept plans are keyed by the lights' and materials' values: a light
    whose specular goes to zero, or a material that loses it, gets its own plan."""
    shiny = scene_with(point=True)
    assert "NO_SPECULAR" not in renderer.plan(shiny).defines
    dark_specular = clshade.Scene(shiny.objects, [dataclasses.replace(shiny.lights[0], specular=(0, 0, 0))],
                                  shiny.camera)
    assert "NO_SPECULAR" in renderer.plan(dark_specular).defines
    matte = clshade.Scene([clshade.Object(o.mesh, MATTE, o.model) for o in shiny.objects], shiny.lights,
                          shiny.camera)
    assert "NO_SPECULAR" in renderer.plan(matte).defines
    assert "NO_SPECULAR" not in renderer.plan(shiny).defines


def test_unhashable_materials_are_planned_without_the_memo():
    """A material that cannot be hashed (not clshade's frozen kind) is planned
    from scratch: the same plan as an equal Material's."""
    from clshade import plan as plan_module

    class UnhashableMaterial(clshade.Material):
        __hash__ = None

    lights = [clshade.PointLight((2, 3, 4))]
    odd = UnhashableMaterial(diffuse=(0.7, 0.5, 0.3), specular=(0, 0, 0))
    with pytest.raises(TypeError):
        hash(odd)
    got = plan_module.make_plan(lights, [odd], rasterizer="numba")
    want = plan_module.make_plan(lights, [clshade.Material(diffuse=(0.7, 0.5, 0.3), specular=(0, 0, 0))],
                                 rasterizer="numba")
    assert got.defines == want.defines and got.features == want.features and "NO_SPECULAR" in got.defines
