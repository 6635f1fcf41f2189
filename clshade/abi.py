"""The kernel interface, declared once: record layouts, contract constants, kernel signatures.

Both sides are made from the declarations here:

- the kernels compile with :func:`header`, a generated prelude that
  ``clshade.programs`` puts in front of every kernel source: one ``#define``
  per record field offset (``LIGHT_RANGE``, ``MATERIAL_KD``, ...) and
  stride, the light kind numbers, the numerical contract's constants, and one
  parameter-list macro per kernel (``SHADE_PIXELS_PARAMS``, ...);
- the host packs records with the same names (:class:`Record` offsets, used by
  clshade.packing and clshade.culling), declares each kernel's scalar argument
  types (:func:`scalar_dtypes`, for ``Kernel.set_scalar_arg_dtypes``) and
  passes arguments by name (:func:`ordered`).

This module imports nothing of clshade, so every other module may use it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Light kinds in the order the kernel's lights array holds them (directional,
#: then point, then spot: the N_DIR, N_POINT, N_SPOT loops).  A SpotLight
#: with cutoff 180 has no cone and is a point light.
LIGHT_KINDS = ("directional", "point", "spot")

#: The numerical contract (docs/design.md): the same constants for the
#: kernels (as CLSHADE_<NAME>) and for clshade.reference.
GEOM_EPS = 1e-30        # a vector whose largest component is <= this has no direction
HALF_EPS = 1e-6         # |L + E| (largest component) below this: no half vector, no specular
SPOT_EDGE_EPS = 1e-6    # within this (in cosine) of the cone's edge counts as inside
ATT_MIN_DENOM = 1e-6    # attenuation denominator floor (finite light at d = 0)
#: Shadow lookups (docs/design.md, "Shadows"): the slope-scaled depth bias is
#: texel(d) * (SHADOW_BIAS_CONST + SHADOW_BIAS_SLOPE * (radius + 1) * min(tan(theta), SHADOW_MAX_SLOPE)),
#: cos(theta) = N.L; a texel no surface covers holds SHADOW_FAR.
SHADOW_BIAS_CONST = 1.0
SHADOW_BIAS_SLOPE = 1.5
SHADOW_MAX_SLOPE = 10.0
SHADOW_FAR = 1e30
CONTRACT = {"GEOM_EPS": GEOM_EPS, "HALF_EPS": HALF_EPS, "SPOT_EDGE_EPS": SPOT_EDGE_EPS,
            "ATT_MIN_DENOM": ATT_MIN_DENOM, "SHADOW_BIAS_CONST": SHADOW_BIAS_CONST,
            "SHADOW_BIAS_SLOPE": SHADOW_BIAS_SLOPE, "SHADOW_MAX_SLOPE": SHADOW_MAX_SLOPE,
            "SHADOW_FAR": SHADOW_FAR}


@dataclass(frozen=True)
class Record:
    """A flat record of reals: fields (name, number of reals) in order, padded to stride.

    Offsets are the running sums of the widths; the kernels see each as
    ``<PREFIX>_<NAME>`` and the stride as ``<PREFIX>_STRIDE``."""
    prefix: str
    fields: tuple
    stride: int

    def __post_init__(self):
        if self.used > self.stride:
            raise ValueError(f"{self.prefix}: fields take {self.used} reals, over the stride {self.stride}")

    @property
    def used(self) -> int:
        """Reals the fields take (the rest of the stride is padding, zero)."""
        return sum(width for _, width in self.fields)

    @property
    def offsets(self) -> dict:
        """{field name: offset of its first real}."""
        out, at = {}, 0
        for name, width in self.fields:
            out[name] = at
            at += width
        return out

    def slice(self, name: str) -> slice:
        """The reals of one field in a record (for numpy packing)."""
        width = dict(self.fields)[name]
        start = self.offsets[name]
        return slice(start, start + width)

    def __getitem__(self, name: str) -> int:
        return self.offsets[name]

    def defines(self) -> dict:
        out = {f"{self.prefix}_{name.upper()}": at for name, at in self.offsets.items()}
        out[f"{self.prefix}_STRIDE"] = self.stride
        out[f"{self.prefix}_USED"] = self.used
        return out


#: One light, in eye space.  Colours ride along: Ia only for range-limited
#: lights (the others are summed into the ambient argument), Id and Is with
#: 1/kc folded in when the plan folds attenuation.
LIGHT = Record("LIGHT", (
    ("position", 4),        # x y z w (w = 0: directional, the direction towards the light)
    ("direction", 3),       # spot axis, unit (spots only)
    ("cos_cutoff", 1),      # cosine of the cone's half-angle (spots only)
    ("exponent", 1),        # cos(phi)^exponent falloff (spots only)
    ("attenuation", 3),     # kc kl kq
    ("is_spot", 1),         # 1 for a light with a cone, else 0
    ("range", 1),           # 0: no range
    ("ambient", 3),         # Ia rgb (range-limited lights only)
    ("diffuse", 3),         # Id rgb
    ("specular", 3),        # Is rgb
), stride=24)

#: One material; the light sum factors it out, so a point reads it once.
MATERIAL = Record("MATERIAL", (
    ("shininess", 1),
    ("alpha", 1),           # output alpha (the diffuse colour's alpha)
    ("ka", 3),
    ("kd", 3),
    ("ks", 3),
), stride=12)

#: One light's shadow map(s), for the light at the same index of the
#: kernel's lights array (a light without shadows has size 0).  A map holds,
#: per texel, the depth along the map's axis (row 2 of its matrix) of the
#: nearest surface, float; texel (x, y) of face f is at shadow_maps[offset
#: + (f * size + y) * size + x], row 0 at the top as in the rasterizer.
#: Each face's matrix takes eye-space points to (x, y, depth, w): x / w and
#: y / w in [-1, 1] over the map (see clshade.shadows).  With bounds = k > 0
#: the maps are followed by each face's block bounds: for block (bx, by) of
#: 2**k x 2**k texels, the least and greatest texel of the block widened by
#: the largest filter radius, at shadow_maps[offset + faces * size * size
#: + 2 * ((f * n + by) * n + bx)] and the next, n = size >> k.
SHADOW = Record("SHADOW", (
    ("offset", 1),          # first texel in shadow_maps, divided by 256 (exact in float32)
    ("size", 1),            # texels per side; 0: this light casts no shadows
    ("faces", 1),           # 1 (spot, directional) or 6 (cube: +x -x +y -y +z -z of world space)
    ("radius", 1),          # PCF radius in texels: 0 none, 1 pcf3, 2 pcf5
    ("texel", 2),           # a texel's world size at depth d: texel[0] + texel[1] * d
    ("to_world", 9),        # eye-to-world rotation, rows (picks a cube face)
    ("centre", 3),          # eye-space light position (cube maps)
    ("matrix", 96),         # per face, 4x4 rows: eye -> (x, y, depth, w)
    ("bounds", 1),          # log2 of the texels per side of a bounds block; 0: no bounds (see below)
), stride=120)

RECORDS = (LIGHT, MATERIAL, SHADOW)


@dataclass(frozen=True)
class Arg:
    """One kernel parameter.  dtype: a numpy dtype, or "real" (float32, or
    float64 for precision='double'); buffer: a __global pointer (out: written
    by the kernel) rather than a scalar."""
    name: str
    dtype: object
    buffer: bool = False
    out: bool = False

    def c_type(self) -> str:
        base = "real" if self.dtype == "real" else {np.dtype(np.int32): "int"}[np.dtype(self.dtype)]
        if not self.buffer:
            return f"const {base} {self.name}"
        return f"__global {base} *{self.name}" if self.out else f"__global const {base} *{self.name}"


def _scalar(name, dtype="real"):
    return Arg(name, dtype)


def _in(name, dtype="real"):
    return Arg(name, dtype, buffer=True)


def _out(name, dtype="real"):
    return Arg(name, dtype, buffer=True, out=True)


I32 = np.int32
BACKGROUND = tuple(_scalar(f"bg_{c}") for c in "rgba")
#: What every lighting kernel takes (lighting.h's LIGHTING_PARAMS).  The extra
#: lights are the range-limited ones of tiled shading; kernels that do not
#: tile pass n_extra = 0.
LIGHTING = (
    _scalar("n_lights", I32),       # lights in `lights`
    _in("lights"),                  # n_lights * LIGHT_STRIDE, eye space, kernel order
    _in("materials"),               # n_materials * MATERIAL_STRIDE
    _in("ambient"),                 # 3: sum of Ia over the lights without a range
    _scalar("n_toon_bands", I32),   # entries in toon_bands
    _in("toon_bands"),              # band lower edges, ascending
    _scalar("n_extra", I32),        # range-limited lights for tiles
    _in("extra_lights"),            # n_extra * LIGHT_STRIDE
    _in("shadows"),                 # n_lights * SHADOW_STRIDE (read only under SHADOWS)
    _in("shadow_maps"),             # every shadow map, concatenated (read only under SHADOWS)
)

#: Every kernel's parameters, in order.  Planes are structure of arrays (x
#: plane, then y, then z); colours are RGBA interleaved.
KERNELS = {
    "shade_pixels": (_scalar("n_pixels", I32), _in("position"), _in("normal"), _in("material", I32),
                     *BACKGROUND, *LIGHTING,
                     _scalar("image_width", I32),       # pixels per row (TILED)
                     _scalar("tiles_x", I32),           # tiles per row (TILED)
                     _in("tile_offsets", I32), _in("tile_lights", I32),
                     _out("color")),
    # shade_pixels at positions and normals interpolated in the kernel (kernels/shade_pixels.cl)
    "shade_barycentrics": (_scalar("n_pixels", I32), _in("face_id", I32),
                           _in("bary"),                 # 3 planes of n_pixels
                           _in("faces", I32),           # n_faces * 3 vertex ids
                           _in("vertex_records"),       # n_vertices * 8: eye-space position, normal, 0, 0
                           _in("material", I32),
                           *BACKGROUND, *LIGHTING,
                           _scalar("image_width", I32), _scalar("tiles_x", I32),
                           _in("tile_offsets", I32), _in("tile_lights", I32),
                           _out("color")),
    "shade_vertices": (_scalar("n_points", I32), _in("position"), _in("normal"), _in("material", I32),
                       *LIGHTING, _out("color")),
    "gouraud_resolve": (_scalar("n_pixels", I32), _in("face_id", I32),
                        _in("bary"),                    # 3 planes of n_pixels
                        _in("faces", I32),              # n_faces * 3 vertex ids
                        _in("vertex_color"),            # n_vertices * 4
                        *BACKGROUND, _out("color")),
    "flat_resolve": (_scalar("n_pixels", I32), _in("face_id", I32),
                     _in("face_color"),                 # n_faces * 4
                     *BACKGROUND, _out("color")),
    # kernels/outline.cl, enqueued after shading only for frames with an outline
    "outline": (_scalar("image_width", I32), _scalar("image_height", I32),
                _in("face_id", I32), _in("material_id", I32),
                _in("depth"),                           # window depth per pixel, in [0, 1]
                _in("face_normal"),                     # n_faces * 3 unit eye-space normals
                _scalar("p22"), _scalar("p23"), _scalar("p32"), _scalar("p33"),   # projection rows 3, 4
                _scalar("depth_threshold"),             # silhouette: relative depth jump per pixel
                _scalar("cos_normal"),                  # crease: cosine of the normal threshold
                _scalar("line_width", I32),             # pixels
                _scalar("flags", I32),                  # 1 silhouette, 2 crease
                _scalar("outline_r"), _scalar("outline_g"), _scalar("outline_b"), _scalar("outline_a"),
                _out("color")),                         # RGBA interleaved, drawn on in place
    "resolve_samples": (_scalar("n_pixels", I32),         # output pixels, width * height
                        _scalar("width", I32),            # output pixels per row
                        _scalar("factor", I32),           # k of the k x k sample grid
                        _in("samples"),                   # (k H) * (k W) * 4, RGBA
                        _out("color")),                   # n_pixels * 4, RGBA
}


def real_dtype(precision: str):
    """numpy dtype of the kernels' real type for a precision name."""
    return np.float64 if precision == "double" else np.float32


def scalar_dtypes(kernel: str, real) -> list:
    """Kernel.set_scalar_arg_dtypes' list: the numpy dtype of each scalar, None for buffers."""
    return [None if a.buffer else np.dtype(real if a.dtype == "real" else a.dtype) for a in KERNELS[kernel]]


def ordered(kernel: str, args: dict) -> list:
    """The values of args (a dict by parameter name) in kernel's parameter order.

    Raises TypeError naming the missing or unknown parameters."""
    names = [a.name for a in KERNELS[kernel]]
    missing = [n for n in names if n not in args]
    extra = [n for n in args if n not in names]
    if missing or extra:
        raise TypeError(f"{kernel}: " + "; ".join(
            part for part in (f"missing arguments {missing}" if missing else "",
                              f"unknown arguments {extra}" if extra else "") if part))
    return [args[n] for n in names]


def header() -> str:
    """The generated prelude every kernel source is compiled with (OpenCL C)."""
    lines = ["/* generated by clshade/abi.py: record offsets, light kinds, contract, kernel parameters */"]
    for record in RECORDS:
        lines += [f"#define {name} {value}" for name, value in record.defines().items()]
    lines += [f"#define KIND_{kind.upper()} {i}" for i, kind in enumerate(LIGHT_KINDS)]
    lines.append(f"#define KIND_ANY {len(LIGHT_KINDS)}   /* decided per light at run time */")
    lines += [f"#define CLSHADE_{name} {value!r}" for name, value in CONTRACT.items()]
    lines.append("#define LIGHTING_PARAMS " + ", ".join(a.c_type() for a in LIGHTING))
    lines.append("#define LIGHTING_ARGS " + ", ".join(a.name for a in LIGHTING))
    for kernel, params in KERNELS.items():
        lines.append(f"#define {kernel.upper()}_PARAMS " + ", ".join(a.c_type() for a in params))
    return "\n".join(lines) + "\n#line 1\n"
