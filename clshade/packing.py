"""Lights, materials and toon bands packed into the flat arrays the kernels read.

The record layouts are clshade.abi's LIGHT and MATERIAL, which the kernels
compile with as well (LIGHT_* and MATERIAL_* offsets).  Everything here is
float64; the renderer casts to the kernel's real type.
"""
from __future__ import annotations

import numpy as np

from . import validate as v
from .abi import ATT_MIN_DENOM, LIGHT, MATERIAL
from .errors import ValidationError
from .scene import Material, check_lights  # noqa: F401 - check_lights is re-exported

LIGHT_STRIDE = LIGHT.stride
MATERIAL_STRIDE = MATERIAL.stride
DEFAULT_TOON_BANDS = (0.75, 0.5, 0.25, 0.0)   # the lecture's table


def toon_bands(toon) -> np.ndarray | None:
    """None for no toon; True for the lecture's table; else the band lower edges.

    Returns the edges sorted ascending (the kernel's order), float64."""
    if toon is None or toon is False:
        return None
    if toon is True:
        toon = DEFAULT_TOON_BANDS
    bands = v.finite_array("toon", toon, (None,))
    if not 1 <= bands.size <= 32:
        raise ValidationError(f"toon: expected 1 to 32 band edges, got {bands.size}")
    if np.any(bands < 0) or np.any(bands > 1):
        raise ValidationError(f"toon: band edges must lie in [0, 1] (values of L.N), got {bands.tolist()}")
    if np.unique(bands).size != bands.size:
        raise ValidationError(f"toon: band edges must be distinct, got {bands.tolist()}")
    return np.sort(bands)


def pack_lights(lights, view: np.ndarray, fold_attenuation: bool = False) -> np.ndarray:
    """(max(n, 1), LIGHT.stride) float64: lights moved to eye space by view (4, 4).

    Colours ride along: Ia (kept only for range-limited lights: the others
    are in ambient_sum), Id, Is.  fold_attenuation: the lights have
    kl = kq = 0, so their constant 1/kc goes into Id and Is here and the
    kernel skips attenuation."""
    out = np.zeros((max(len(lights), 1), LIGHT.stride))
    rot = view[:3, :3]
    # the record's columns looked up once, not per light (at 1024 lights the lookups were most
    # of this function's 20 ms)
    position, attenuation, direction = LIGHT.slice("position"), LIGHT.slice("attenuation"), LIGHT.slice("direction")
    ambient, diffuse, specular = LIGHT.slice("ambient"), LIGHT.slice("diffuse"), LIGHT.slice("specular")
    cos_cutoff, exponent, is_spot, reach = LIGHT["cos_cutoff"], LIGHT["exponent"], LIGHT["is_spot"], LIGHT["range"]
    for i, light in enumerate(lights):
        row = out[i]
        row[position] = view @ np.asarray(light.position)
        row[attenuation] = light.attenuation
        if light.kind == "spot":
            d = rot @ np.asarray(light.direction)
            row[direction] = d / np.linalg.norm(d)
            row[cos_cutoff] = light.cos_cutoff
            row[exponent] = light.exponent
            row[is_spot] = 1.0
        row[reach] = light.range or 0.0
        if light.range is not None:
            row[ambient] = light.ambient[:3]
        scale = 1.0
        if fold_attenuation and not light.directional:
            scale = 1.0 / max(light.attenuation[0], ATT_MIN_DENOM)
        row[diffuse] = np.multiply(light.diffuse[:3], scale)
        row[specular] = np.multiply(light.specular[:3], scale)
    return out


#: The largest attenuation denominator kc + kl d + kq d^2 the fast build may
#: meet: -cl-fast-relaxed-math assumes no Inf, and there 1 / Inf comes out NaN
#: (the IEEE float build gets 0, the right answer).  Below float32's 3.4e38
#: with room for rounding.
FAST_MAX_DENOMINATOR = 1e37


def bounding_sphere(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(centres (1, 3), radii (1,)): a sphere holding every row of points (N, 3)
    (the box's centre; none for no points)."""
    if not points.shape[0]:
        return np.zeros((0, 3)), np.zeros(0)
    centre = (points.min(axis=0) + points.max(axis=0)) / 2
    return centre[None], np.array([np.max(np.linalg.norm(points - centre, axis=1))])


def check_fast_attenuation(lights, view: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> None:
    """For precision='fast': ValidationError naming the first positional light
    whose attenuation denominator can exceed FAST_MAX_DENOMINATOR at a point
    of the spheres (centres (n, 3), radii (n,), eye space) the lit points lie
    in; view (4, 4) moves the lights there."""
    if not len(centres):
        return
    for i, light in enumerate(lights):
        kc, kl, kq = light.attenuation
        if light.directional or (kl == 0 and kq == 0):
            continue        # no attenuation, or 1/kc folded into the colours on the host
        pos = (view @ np.asarray(light.position))[:3]
        d = float(np.max(np.linalg.norm(centres - pos, axis=1) + radii))
        denominator = kc + kl * d + kq * d * d
        if denominator > FAST_MAX_DENOMINATOR:
            raise ValidationError(
                f"lights[{i}].attenuation: {light.attenuation} reaches {denominator:.3g} at distance {d:.3g} "
                f"(the farthest point it may light), beyond float32's range, which precision='fast' "
                f"(-cl-fast-relaxed-math) cannot handle; use precision='float' or smaller coefficients")


def ambient_sum(lights) -> np.ndarray:
    """(3,) float64: the sum of Ia over every light without a range (also
    lights the plan dropped: a light that lights nothing still adds its ambient)."""
    out = np.zeros(3)
    for light in lights:
        if light.range is None:
            out += light.ambient[:3]
    return out


def pack_materials(materials) -> np.ndarray:
    """(n, MATERIAL.stride) float64: shininess, output alpha, ka, kd, ks (RGB)."""
    out = np.zeros((len(materials), MATERIAL.stride))
    for i, m in enumerate(materials):
        out[i, MATERIAL["shininess"]] = m.shininess
        out[i, MATERIAL["alpha"]] = m.diffuse[3]
        out[i, MATERIAL.slice("ka")] = m.ambient[:3]
        out[i, MATERIAL.slice("kd")] = m.diffuse[:3]
        out[i, MATERIAL.slice("ks")] = m.specular[:3]
    return out


def check_material(material) -> Material:
    if not isinstance(material, Material):
        raise ValidationError(f"material: expected a clshade.Material, got {type(material).__name__}")
    return material
