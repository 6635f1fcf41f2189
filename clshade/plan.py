"""The plan: which features a frame needs, why, and the kernel variant that follows.

``make_plan`` looks at the lights, materials and (for whole scenes) the
objects' bounds and the view frustum.  Its Plan lists each feature as on or
off with a reason, the lights kept (in the order the kernel wants them:
directional, point, spot), the lights dropped and why, whether per-pixel
shading goes tiled, and the ``-D`` defines that specialise the kernel.
``specialize=False`` gives the uber plan: every light, every feature behind
run-time branches, one kernel for all scenes.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from . import abi, culling, packing, shadows as _shadows, transforms

#: Per-pixel shading goes tiled from this many range-limited lights on (tiles
#: cost a host pass over the G-buffer; below this brute force is cheaper).
TILED_MIN_LIGHTS = 32
#: Up to this many lights the kernel's light loops have compile-time counts
#: and unroll; beyond, one run-time loop keeps build times short.
MAX_UNROLLED_LIGHTS = 64


@dataclass(frozen=True)
class Feature:
    """One line of the plan: a feature switched on or off (on = None: a setting, not a switch)."""
    name: str
    on: bool | None
    reason: str


@dataclass(frozen=True)
class Plan:
    """What one frame simulates.

    lights: the lights the kernel loops over for every point, kernel order.
    tile_lights: range-limited lights culled per screen tile (tiled only).
    light_ids, tile_light_ids: their indices in the scene's light list.
    dropped: (scene light index, reason) of lights that provably light nothing
    visible.  all_lights: every light of the scene (their ambient sum is kept
    even when dropped).  defines: the -D build options of the variant.
    rasterizer: the host rasterizer of the frame (None: a point set, no raster)."""
    shading: str
    specular_model: str
    precision: str
    specialize: bool
    tiled: bool
    lights: tuple
    light_ids: tuple
    tile_lights: tuple
    tile_light_ids: tuple
    dropped: tuple
    all_lights: tuple
    features: tuple
    defines: tuple
    fold_attenuation: bool
    rasterizer: str | None = None
    # per light of `lights`: its clshade.shadows.ShadowSpec, None where it casts no shadows
    shadows: tuple = ()

    def feature(self, name: str) -> Feature:
        for f in self.features:
            if f.name == name:
                return f
        raise KeyError(name)

    def explain(self) -> str:
        """One line per feature: 'name: on|off (reason)', then the lights dropped."""
        lines = [f"{f.name}: {f.reason}" if f.on is None else f"{f.name}: {'on' if f.on else 'off'} ({f.reason})"
                 for f in self.features]
        lines += [f"light {i}: dropped ({why})" for i, why in self.dropped]
        lines.append("variant: " + (" ".join(f"-D{d}" for d in self.defines) or "(uber kernel, no defines)"))
        return "\n".join(lines)


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


class _LightTable:
    """The lights' fields that the plan reads, as arrays made in one pass
    over the lights (at 1024 lights, reading them per light in each of the
    plan's loops took most of its 10 ms): n lights.

    position (n, 4) float64 (w = 1 for points, 0 for directions);
    directional, spot, shadows, has_range (n,) bool; range (n,) float64 (0
    where none); kind (n,) int64, the index of each light's kind in
    abi.LIGHT_KINDS (the kernel's order); ambient, diffuse, specular (n, 3)
    float64 (RGB); attenuation (n, 3) float64 (kc, kl, kq)."""

    def __init__(self, lights):
        n = len(lights)
        order = {kind: i for i, kind in enumerate(abi.LIGHT_KINDS)}

        def column(values, dtype):
            return np.fromiter(values, dtype, count=n)
        self.position = packing.light_rows(lights, "position", 4)
        self.directional = self.position[:, 3] == 0.0
        self.kind = column((order[lt.kind] for lt in lights), np.int64)
        self.spot = self.kind == order["spot"]
        self.shadows = column((bool(getattr(lt, "shadows", False)) for lt in lights), bool)
        self.has_range = column((lt.range is not None for lt in lights), bool)
        self.range = column((lt.range or 0.0 for lt in lights), np.float64)
        self.ambient, self.diffuse, self.specular = (packing.light_rows(lights, name, 3)
                                                     for name in ("ambient", "diffuse", "specular"))
        self.attenuation = packing.light_rows(lights, "attenuation", 3)

    def dark(self) -> np.ndarray:
        """(n,) bool: the lights whose diffuse and specular colours are all zero."""
        return ~np.any(self.diffuse != 0, axis=1) & ~np.any(self.specular != 0, axis=1)


class _LightReach:
    """What the drop tests need of every positional light, computed for all of
    them at once (one transform, one frustum test and one distance table
    instead of numpy calls per light, which at 1024 lights took 50 ms of a
    frame's plan): pos (n, 3) eye-space positions (the view's product in
    clshade.transforms' fixed order; zero for directional lights);
    in_frustum (n,) bool, each range-limited light's range sphere against
    the frustum; gap (n, S) each light's distance to each visible sphere's
    surface (the rows of np.linalg.norm per light); reaches (n,) bool, some
    visible sphere lies within a range-limited light's range."""

    def __init__(self, table: _LightTable, visible_spheres, frustum, view):
        n = table.position.shape[0]
        self.pos = transforms.transform_points(view, table.position[:, :3]) if n else np.zeros((0, 3))
        self.pos[table.directional] = 0.0
        self.in_frustum = culling.spheres_in_frustum(np.column_stack([self.pos, table.range]), frustum) if n else \
            np.zeros(0, bool)
        spheres = visible_spheres
        self.gap = np.linalg.norm(spheres[None, :, :3] - self.pos[:, None, :], axis=2) - spheres[None, :, 3]
        self.reaches = np.any(self.gap <= table.range[:, None], axis=1)

    def may_drop(self, table: _LightTable) -> np.ndarray:
        """(n,) bool: the lights _drop_reason may give a reason for; it gives
        None for every other one (colours not all zero, and directional, or
        neither range-limited nor a spot, or range-limited, in the frustum
        and within range of a visible sphere, and not a spot)."""
        out_of_reach = table.has_range & ~table.directional & ~(self.in_frustum & self.reaches)
        return table.dark() | out_of_reach | (table.spot & ~table.directional)


def _drop_reason(light, scene, visible_spheres, view, reach: _LightReach, i: int) -> str | None:
    """Why light (lights[i]) can be proven to light nothing visible, or None."""
    if not any(light.diffuse[:3]) and not any(light.specular[:3]):
        if light.range is None:
            return "diffuse and specular are zero; its ambient is kept"
        if not any(light.ambient[:3]):
            return "all its colours are zero"
    if scene is None or light.directional:
        return None
    pos = reach.pos[i]
    spheres = visible_spheres
    if light.range is not None:
        if not reach.in_frustum[i]:
            return f"its range {light.range:g} lies outside the view frustum"
        spheres = spheres[reach.gap[i] <= light.range]
        if len(spheres) == 0:
            return f"its range {light.range:g} reaches no visible object"
    if light.kind == "spot":
        axis = view[:3, :3] @ np.asarray(light.direction)
        axis = axis / np.linalg.norm(axis)
        # a range-limited light's ambient is windowed but not coned: it must stay if it has any
        coned = light.range is None or not any(light.ambient[:3])
        if coned and not culling.cone_reaches_spheres(pos, axis, light.cos_cutoff, spheres).any():
            return "its cone reaches no visible object" + ("; its ambient is kept" if light.range is None else "")
    return None


def viewer_of(camera) -> str:
    """The viewer a camera implies (clshade.settings.VIEWERS): "infinite" for
    an orthographic camera (its view rays are all parallel to -z, so the
    direction to the viewer is +z at every point), "local" for a perspective
    one (the eye at the origin)."""
    return "infinite" if camera.projection == "orthographic" else "local"


def _viewer_feature(viewer: str) -> Feature:
    if viewer == "infinite":
        return Feature("viewer at infinity", True, "orthographic camera: parallel view rays, E = (0, 0, 1)")
    return Feature("viewer at infinity", False, "perspective camera: local viewer, E = normalize(-p)")


def _shadow_plan(lights, scene, shadow_map, shadow_filter) -> tuple:
    """(specs per light of lights, the shadows Feature, defines): shadows are
    compiled in (SHADOWS) only when some kept light casts them."""
    specs = tuple(_shadows.spec_of(lt, shadow_map, shadow_filter) if scene is not None else None
                  for lt in lights)
    if not any(s is not None for s in specs):
        reason = ("points without a scene: nothing casts shadows" if scene is None and
                  any(getattr(lt, "shadows", False) for lt in lights) else "no light casts shadows")
        return (), Feature("shadows", False, reason), ()
    return specs, Feature("shadows", True, _shadows.describe(lights, specs)), ("SHADOWS",)


#: Plans of at most this many lights, none with a range or a cone, are kept
#: (_plan_of_lights, the last MEMO_PLANS of them): a frame loop plans the
#: same lights and materials every frame.
MEMO_LIGHTS = 16
MEMO_PLANS = 64
# what _plan_of_lights passes for "a frame's scene": such a plan reads only whether there is one
_A_SCENE = object()


def make_plan(lights, materials, *, shading: str = "phong", specular: str = "blinn", precision: str = "float",
              specialize: bool = True, tiled=None, scene=None, aspect: float = 1.0, viewer=None,
              rasterizer=None, shadow_map: int = _shadows.DEFAULT_MAP_SIZE,
              shadow_filter: str = _shadows.DEFAULT_FILTER, spheres=None) -> Plan:
    """Plan a frame (scene given) or a point set (scene None: no culling).

    lights: the scene's lights; materials: every material in use; tiled: None
    (decide), True or False (only per-pixel shading can tile); viewer: "local"
    or "infinite" (None: from the scene's camera, local without a scene);
    rasterizer: the frame's host rasterizer, listed as a setting (None: not
    listed); shadow_map, shadow_filter: the map size and filter of lights
    casting shadows that do not set their own (clshade.shadows); spheres: the
    scene's culling.object_spheres where the caller has them (None: made here).

    Without range-limited lights and spotlights no light is dropped for what
    the camera sees, so the plan reads of the scene only its camera's viewer
    and whether there is a scene: up to MEMO_LIGHTS such lights, the plan
    comes from _plan_of_lights, which keeps the last MEMO_PLANS (lights and
    materials are frozen, so equal ones give the same plan)."""
    lights = tuple(lights)
    if viewer is None:
        viewer = viewer_of(scene.camera) if scene is not None else "local"
    if len(lights) <= MEMO_LIGHTS and all(lt.range is None and lt.kind != "spot" for lt in lights):
        try:
            return _plan_of_lights(lights, tuple(materials), shading, specular, precision, specialize, tiled,
                                   scene is not None, viewer, rasterizer, shadow_map, shadow_filter)
        except TypeError:       # something unhashable among them (not clshade's frozen lights and materials)
            pass
    return _make_plan(lights, materials, shading, specular, precision, specialize, tiled, scene, aspect, viewer,
                      rasterizer, shadow_map, shadow_filter, spheres)


@functools.lru_cache(maxsize=MEMO_PLANS)
def _plan_of_lights(lights: tuple, materials: tuple, shading, specular, precision, specialize, tiled,
                    framed: bool, viewer, rasterizer, shadow_map, shadow_filter) -> Plan:
    """make_plan of lights without a range or a cone (framed: for a frame's
    scene; the plan reads nothing else of it)."""
    return _make_plan(lights, materials, shading, specular, precision, specialize, tiled,
                      _A_SCENE if framed else None, 1.0, viewer, rasterizer, shadow_map, shadow_filter, None)


def _make_plan(lights: tuple, materials, shading, specular, precision, specialize, tiled, scene, aspect, viewer,
               rasterizer, shadow_map, shadow_filter, spheres) -> Plan:
    """make_plan's work (viewer given)."""
    raster = (Feature("rasterizer", None, rasterizer),) if rasterizer is not None else ()
    per_pixel = shading in ("phong", "toon")
    features = []
    # not a specialisation but part of the model: the uber kernel gets it too
    viewer_defines = ("VIEWER_AT_INFINITY",) if viewer == "infinite" else ()
    if not specialize:
        defines = ("TILE_SIZE=%d" % culling.TILE_SIZE,) + viewer_defines
        features = [
            Feature("specialize", False, "specialize=False: one uber kernel, every feature tested at run time"),
            Feature("lights", bool(lights), f"{_plural(len(lights), 'light')}, none dropped"),
            Feature("toon", shading == "toon", f"shading is {shading}"),
            Feature("specular model", None, specular),
            Feature("precision", None, precision),
            Feature("tiled", False, "brute force: every pixel loops over every light"),
            _viewer_feature(viewer),
        ]
        specs, shadow_feature, shadow_defines = _shadow_plan(lights, scene, shadow_map, shadow_filter)
        return Plan(shading, specular, precision, False, False, lights, tuple(range(len(lights))), (), (), (),
                    lights, tuple(features) + (shadow_feature,) + raster, defines + shadow_defines, False,
                    rasterizer, specs)

    table = _LightTable(lights)
    kept, dropped = [], []
    visible = reach = view = None
    if scene is not None and bool(np.any(table.has_range | table.spot)):
        # the tests that look at the visible objects are for range-limited lights and spots
        # only: without any, the camera, the frustum, the objects' bounds and the
        # light-to-object distances are not needed (about 0.1 ms of a one-light frame's plan)
        view = scene.camera.view
        frustum = culling.camera_frustum(scene.camera, aspect)
        if spheres is None:
            spheres = culling.object_spheres(scene)
        visible = spheres[culling.spheres_in_frustum(spheres, frustum)]
        reach = _LightReach(table, visible, frustum, view)
    # only the lights the drop tests may drop go through them one by one (without range-limited
    # lights and spots, _LightReach.may_drop's test is that of dark lights alone)
    maybe = reach.may_drop(table) if reach is not None else \
        table.dark() if scene is not None else np.ones(len(lights), bool)
    for i, light in enumerate(lights):
        why = _drop_reason(light, scene, visible, view, reach, i) if maybe[i] else None
        if why is None:
            kept.append(i)
        else:
            dropped.append((i, why))

    ranged = [i for i in kept if lights[i].range is not None]
    if tiled is None:
        use_tiles = per_pixel and len(ranged) >= TILED_MIN_LIGHTS
        tile_reason = (f"{_plural(len(ranged), 'range-limited light')} "
                       f"{'>=' if use_tiles else '<'} {TILED_MIN_LIGHTS}" if per_pixel
                       else f"{shading} shading lights vertices or faces, not pixels")
    else:
        use_tiles = bool(tiled) and per_pixel and bool(ranged)
        tile_reason = "tiled=%s requested" % tiled + ("" if use_tiles or not tiled else
                                                      " but nothing to tile (no per-pixel range-limited light)")
    kept_ids = np.array(kept, dtype=np.int64)
    # lights casting shadows stay in the main loops, where the lookups are (kernels/shadow.h)
    tiles_it = (table.has_range & ~table.shadows)[kept_ids] if use_tiles else np.zeros(len(kept), bool)
    # kernel order (by kind, stable: scene order within a kind); the tiled lights in the same
    # order as brute force would use, so that both sum the same terms in the same order
    main_ids = kept_ids[~tiles_it]
    main_ids = main_ids[np.argsort(table.kind[main_ids], kind="stable")]
    extra_ids = kept_ids[tiles_it]
    extra_ids = extra_ids[np.argsort(table.kind[extra_ids], kind="stable")]
    main, extra = main_ids.tolist(), extra_ids.tolist()
    counts = dict(zip(abi.LIGHT_KINDS, np.bincount(table.kind[main_ids], minlength=len(abi.LIGHT_KINDS)).tolist()))
    main_lights = tuple(lights[i] for i in main)
    positional = kept_ids[~table.directional[kept_ids]]

    attenuation = bool(np.any(table.attenuation[positional, 1:] > 0))
    if attenuation:
        att_reason = "a positional light has kl or kq > 0"
    elif len(positional):
        att_reason = "every positional light has kl = kq = 0 (1/kc folded into its colours)"
    else:
        att_reason = "no point light or spotlight"
    any_mat_spec = any(any(m.specular[:3]) for m in materials)
    any_light_spec = bool(np.any(table.specular[kept_ids] != 0))
    spec_on = any_mat_spec and any_light_spec
    spec_reason = (f"{specular} model" if spec_on else
                   "every material's specular is zero" if not any_mat_spec else
                   "every light's specular is zero" if kept else "no light to reflect")
    # every light without a range adds its ambient, kept or dropped
    with_ambient = ~table.has_range
    with_ambient[kept_ids] = True
    ambient_lights = table.ambient[with_ambient]
    ambient_sum = bool(len(ambient_lights) and materials) and bool(np.any(
        np.array([m.ambient[:3] for m in materials])[:, None, :] * ambient_lights[None, :, :]))
    range_main = bool(np.any(table.has_range[main_ids]))

    features = [
        Feature("specialize", True, "kernel built for this scene's features"),
        Feature("directional", counts["directional"] > 0,
                f"{_plural(counts['directional'], 'light')}" if counts["directional"] else "no directional light (w = 0)"),
        Feature("point", counts["point"] > 0,
                f"{_plural(counts['point'], 'light')}" if counts["point"] else "no point light (w = 1)"),
        Feature("spot", counts["spot"] > 0,
                f"{_plural(counts['spot'], 'light')}, cone test per point" if counts["spot"]
                else "no SpotLight in the scene" if not table.spot.any()
                else "every SpotLight was dropped or is tiled"),
        Feature("attenuation", attenuation, att_reason),
        Feature("specular", spec_on, spec_reason),
        Feature("ambient", ambient_sum, "sum of Ia over lights without range precomputed, times ka"
                if ambient_sum else "every ka*Ia is zero"),
        Feature("range window", range_main or bool(extra),
                f"{_plural(len(ranged), 'range-limited light')}" if ranged else "no light has a range"),
        Feature("toon", shading == "toon", f"shading is {shading}"),
        Feature("specular model", None, specular),
        Feature("precision", None, precision),
        Feature("tiled", use_tiles, (f"{culling.TILE_SIZE}x{culling.TILE_SIZE} tiles, lights culled per tile; "
                                     if use_tiles else "brute force; ") + tile_reason),
        _viewer_feature(viewer),
    ]
    unrolled = len(main) <= MAX_UNROLLED_LIGHTS
    features.insert(1, Feature("light loop", unrolled, f"{_plural(len(main), 'light')} unrolled, one loop per kind"
                               if unrolled else f"{len(main)} lights > {MAX_UNROLLED_LIGHTS}: one run-time loop "
                               "(unrolling more costs compile time, not frame time)"))
    defines = [f"N_DIR={counts['directional']}", f"N_POINT={counts['point']}", f"N_SPOT={counts['spot']}"] \
        if unrolled else []
    defines.append(f"TILE_SIZE={culling.TILE_SIZE}")
    if not attenuation:
        defines.append("NO_ATTENUATION")
    if not spec_on:
        defines.append("NO_SPECULAR")
    if not range_main:
        defines.append("NO_RANGE")
    if not ambient_sum:
        defines.append("NO_AMBIENT")
    if use_tiles:
        defines.append("TILED")
    defines += viewer_defines
    specs, shadow_feature, shadow_defines = _shadow_plan(main_lights, scene, shadow_map, shadow_filter)
    features.append(shadow_feature)
    defines += shadow_defines
    return Plan(shading, specular, precision, True, use_tiles, main_lights, tuple(main),
                tuple(lights[i] for i in extra), tuple(extra), tuple(dropped), lights, tuple(features) + raster,
                tuple(defines), not attenuation, rasterizer, specs)
