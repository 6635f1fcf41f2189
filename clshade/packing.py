"""Lights, materials and toon bands packed into the flat arrays the kernels read.

The record layouts are the ones lighting.h declares (LIGHT_STRIDE,
MATERIAL_STRIDE).  Everything here is float64; the renderer
casts to the kernel's real type.
"""
from __future__ import annotations

import numpy as np

from . import validate as v
from .errors import ValidationError
from .scene import Material, SpotLight, check_lights  # noqa: F401 - check_lights is re-exported

LIGHT_STRIDE = 24
MATERIAL_STRIDE = 12
ATT_MIN_DENOM = 1e-6                           # lighting.h's floor of the attenuation denominator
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
    """(max(n, 1), LIGHT_STRIDE) float64: lights moved to eye space by view (4, 4).

    Colours ride along: Ia (kept only for range-limited lights: the others
    are in ambient_sum), Id, Is.  fold_attenuation: the lights have
    kl = kq = 0, so their constant 1/kc goes into Id and Is here and the
    kernel skips attenuation."""
    out = np.zeros((max(len(lights), 1), LIGHT_STRIDE))
    rot = view[:3, :3]
    for i, light in enumerate(lights):
        pos = view @ np.asarray(light.position)
        out[i, 0:4] = pos
        out[i, 9:12] = light.attenuation
        if isinstance(light, SpotLight) and light.cutoff != 180.0:
            d = rot @ np.asarray(light.direction)
            out[i, 4:7] = d / np.linalg.norm(d)
            out[i, 7] = light.cos_cutoff
            out[i, 8] = light.exponent
            out[i, 12] = 1.0
        out[i, 13] = light.range or 0.0
        if light.range is not None:
            out[i, 14:17] = light.ambient[:3]
        scale = 1.0
        if fold_attenuation and not light.directional:
            scale = 1.0 / max(light.attenuation[0], ATT_MIN_DENOM)
        out[i, 17:20] = np.multiply(light.diffuse[:3], scale)
        out[i, 20:23] = np.multiply(light.specular[:3], scale)
    return out


def ambient_sum(lights) -> np.ndarray:
    """(3,) float64: the sum of Ia over every light without a range (also
    lights the plan dropped: a light that lights nothing still adds its ambient)."""
    out = np.zeros(3)
    for light in lights:
        if light.range is None:
            out += light.ambient[:3]
    return out


def pack_materials(materials) -> np.ndarray:
    """(n, MATERIAL_STRIDE) float64: shininess, output alpha, ka, kd, ks (RGB)."""
    out = np.zeros((len(materials), MATERIAL_STRIDE))
    for i, m in enumerate(materials):
        out[i, 0] = m.shininess
        out[i, 1] = m.diffuse[3]
        out[i, 2:5] = m.ambient[:3]
        out[i, 5:8] = m.diffuse[:3]
        out[i, 8:11] = m.specular[:3]
    return out


def check_material(material) -> Material:
    if not isinstance(material, Material):
        raise ValidationError(f"material: expected a clshade.Material, got {type(material).__name__}")
    return material
