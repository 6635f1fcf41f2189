"""The names of every render setting, defined once, and their validation.

A frame's settings are checked here, all at once and before anything is
planned, built or rasterized (:func:`frame_settings`); what comes out is a
:class:`FrameSettings` that the later stages read without checking again.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import abi
from . import validate as v
from .errors import ValidationError

#: Shading modes: lighting once per face, per vertex, per pixel, per pixel with L.N in bands.
SHADINGS = ("flat", "gouraud", "phong", "toon")
#: Specular models: Blinn's half vector, Phong's reflect vector.
SPECULAR_MODELS = ("blinn", "phong")
#: Kernel precisions: IEEE float32, float32 with -cl-fast-relaxed-math, float64 (cl_khr_fp64).
PRECISIONS = ("float", "fast", "double")
#: Where the viewer is for the specular term: "local" (E = normalize(-p), the
#: eye at the origin: perspective cameras) or "infinite" (E = (0, 0, 1) at
#: every point: orthographic cameras, whose view rays are parallel; GL's
#: non-local viewer).  Built as -DVIEWER_AT_INFINITY.
VIEWERS = ("local", "infinite")
#: Host rasterizers that write the G-buffer (clshade.raster.rasterize's backend).
RASTERIZERS = ("numba", "numpy")
#: The rasterizer a Renderer uses unless told otherwise.
DEFAULT_RASTERIZER = "numba"


@dataclass(frozen=True)
class FrameSettings:
    """One frame's validated settings.

    bands: the toon band edges (ascending float64, clshade.packing.toon_bands)
    for shading='toon', else None; tiled: None (the plan decides), True or
    False; rasterizer: one of RASTERIZERS; outline: None (no outline) or a
    clshade.outline.Outline."""
    shading: str
    specular: str
    precision: str
    bands: np.ndarray | None
    specialize: bool
    tiled: bool | None
    rasterizer: str
    outline: object = None
    # size and filter of shadow maps for lights that do not set their own (clshade.shadows)
    shadow_map: int = 2048
    shadow_filter: str = "pcf3"

    @property
    def real(self):
        """numpy dtype of the kernels' real type (float32, float64 for 'double')."""
        return abi.real_dtype(self.precision)

    @property
    def toon(self) -> bool:
        return self.bands is not None


def check_tiled(tiled):
    if tiled is not None and not isinstance(tiled, (bool, np.bool_)):
        raise ValidationError(f"tiled: expected None (decide), True or False, got {tiled!r}")
    return tiled


def check_rasterizer(rasterizer: str) -> str:
    return v.choice("rasterizer", rasterizer, RASTERIZERS)


def frame_settings(*, shading="phong", specular="blinn", precision="float", toon=True, specialize=True,
                   tiled=None, rasterizer=DEFAULT_RASTERIZER, outline=None, shadow_map=None,
                   shadow_filter=None) -> FrameSettings:
    """Check every setting of a frame; ValidationError names the first bad one.

    toon: True (the lecture's bands) or a sequence of band edges; read only
    for shading='toon', which needs bands.  outline: None, True or a table
    (clshade.outline.check_outline).  shadow_map, shadow_filter: None for
    clshade.shadows' defaults."""
    from .outline import check_outline
    from .packing import toon_bands
    v.choice("shading", shading, SHADINGS)
    v.choice("specular", specular, SPECULAR_MODELS)
    v.choice("precision", precision, PRECISIONS)
    bands = toon_bands(toon) if shading == "toon" else None
    if shading == "toon" and bands is None:
        raise ValidationError("toon: shading='toon' needs bands (True or a sequence), got None")
    v.flag("specialize", specialize)
    from . import shadows
    shadow_map = shadows.DEFAULT_MAP_SIZE if shadow_map is None else shadows.check_map_size("shadow_map", shadow_map)
    shadow_filter = shadows.DEFAULT_FILTER if shadow_filter is None else \
        shadows.check_filter("shadow_filter", shadow_filter)
    return FrameSettings(shading, specular, precision, bands, bool(specialize), check_tiled(tiled),
                         check_rasterizer(rasterizer), check_outline(outline), shadow_map, shadow_filter)
