"""Lights, materials and toon bands packed into the flat arrays the kernels read.

The record layouts are clshade.abi's LIGHT and MATERIAL, which the kernels
compile with as well (LIGHT_* and MATERIAL_* offsets).  Everything here is
float64; the renderer casts to the kernel's real type.
"""
from __future__ import annotations

import itertools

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


def light_rows(lights, field: str, width: int) -> np.ndarray:
    """(n, width) float64: the first `width` numbers of each light's tuple
    field (position, ambient, attenuation, ...), read in one pass (several
    times faster than np.array of a list of tuples at a thousand lights)."""
    flat = itertools.chain.from_iterable(getattr(light, field)[:width] for light in lights)
    return np.fromiter(flat, np.float64, count=len(lights) * width).reshape(len(lights), width)


def pack_lights(lights, view: np.ndarray, fold_attenuation: bool = False) -> np.ndarray:
    """(max(n, 1), LIGHT.stride) float64: lights moved to eye space by view (4, 4).

    Colours ride along: Ia (kept only for range-limited lights: the others
    are in ambient_sum), Id, Is.  fold_attenuation: the lights have
    kl = kq = 0, so their constant 1/kc goes into Id and Is here and the
    kernel skips attenuation.

    The fields are read from the lights once and written column by column
    (at 1024 lights, filling the records light by light took 6.8 ms a
    frame); each light's eye-space position is still its own product
    view @ position, as clshade.reference computes it, so the records are
    the same bit for bit."""
    n = len(lights)
    out = np.zeros((max(n, 1), LIGHT.stride))
    if n == 0:
        return out
    position = light_rows(lights, "position", 4)
    attenuation = light_rows(lights, "attenuation", 3)
    has_range = np.fromiter((light.range is not None for light in lights), bool, count=n)
    out[:n, LIGHT.slice("position")] = [view @ p for p in position]
    out[:n, LIGHT.slice("attenuation")] = attenuation
    out[:n, LIGHT["range"]] = np.fromiter((light.range or 0.0 for light in lights), np.float64, count=n)
    out[:n, LIGHT.slice("ambient")] = np.where(has_range[:, None], light_rows(lights, "ambient", 3), 0.0)
    scale = np.ones(n)
    if fold_attenuation:
        positional = position[:, 3] != 0.0
        scale[positional] = 1.0 / np.maximum(attenuation[positional, 0], ATT_MIN_DENOM)
    out[:n, LIGHT.slice("diffuse")] = light_rows(lights, "diffuse", 3) * scale[:, None]
    out[:n, LIGHT.slice("specular")] = light_rows(lights, "specular", 3) * scale[:, None]
    rot = view[:3, :3]
    direction, cos_cutoff, exponent, is_spot = \
        LIGHT.slice("direction"), LIGHT["cos_cutoff"], LIGHT["exponent"], LIGHT["is_spot"]
    for i, light in enumerate(lights):
        if light.kind == "spot":
            d = rot @ np.asarray(light.direction)
            row = out[i]
            row[direction] = d / np.linalg.norm(d)
            row[cos_cutoff] = light.cos_cutoff
            row[exponent] = light.exponent
            row[is_spot] = 1.0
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
