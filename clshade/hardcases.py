"""The catalogue of numerically hard inputs and their agreed answers.

Each PointCase is a set of eye-space points with normals, a material and
lights, fed to the lighting (``Renderer.shade_points`` and
``reference.shade_points``).  ``expect`` is the answer the numerical contract
fixes, derived by hand from the equations (never computed by clshade); None
where only agreement with the float64 reference is asserted.  The test suite
(tests/test_hardcases.py) and the report (bench/hardcases.py) both read it.

Unless a case says otherwise: material ambient 0.1, diffuse 0.6, specular
0.5 (grey), shininess 20; each light ambient 0.2, diffuse and specular 1.  So
"ambient only" is 0.02, and a point lit head-on with the eye on the normal is
0.02 + 0.6 + 0.5 = 1.12.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .scene import Material, PointLight, SpotLight

GREY = Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0.5, 0.5, 0.5), shininess=20)
MATTE = Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0, 0, 0), shininess=20)
AMBIENT_ONLY = 0.02
HEAD_ON = 1.12
ON_AXIS = [[0.0, 0.0, -5.0]]          # a point straight ahead of the eye
FACING = [[0.0, 0.0, 1.0]]            # normal towards the eye


def grey(value: float, alpha: float = 1.0) -> list:
    return [value, value, value, alpha]


@dataclass(frozen=True)
class PointCase:
    name: str
    positions: list
    normals: list
    lights: tuple
    material: Material = GREY
    specular: str = "blinn"
    expect: list | None = None       # (N, 4) agreed answer, or None: agree with the reference
    note: str = ""

    def arrays(self):
        return np.asarray(self.positions, dtype=np.float64), np.asarray(self.normals, dtype=np.float64)


def _light(pos, **kw):
    return PointLight(pos, **kw)


def _dir_at(angle_deg: float):
    """Directional light at angle_deg from the +z normal, in the xz plane."""
    t = math.radians(angle_deg)
    return PointLight((math.sin(t), 0.0, math.cos(t), 0.0))


def _spot(cutoff, direction=(0, 0, -1), exponent=0.0, position=(0, 0, -4)):
    return SpotLight(position, direction=direction, cutoff=cutoff, exponent=exponent)


def _shiny(beta):
    return Material(ambient=(0.1, 0.1, 0.1), diffuse=(0.6, 0.6, 0.6), specular=(0.5, 0.5, 0.5), shininess=beta)


# Large-coordinate grids: integers are exact in float32 up to 2**24, so the
# kernel sees the very same input as the float64 reference.
def _far_grid(offset: float):
    g = np.stack(np.meshgrid(np.arange(-2, 3), np.arange(-2, 3), indexing="ij"), -1).reshape(-1, 2)
    pts = np.column_stack([g[:, 0] + offset, g[:, 1] + offset, np.full(len(g), -offset)])
    nrm = np.tile([0.0, 0.0, 1.0], (len(g), 1)) + 0.1 * np.column_stack([g, np.zeros(len(g))])
    return pts.tolist(), nrm.tolist()


_FAR6 = _far_grid(1e6)
_FAR7 = _far_grid(1.6e7)

CASES: tuple = (
    PointCase("zero-length normal", ON_AXIS, [[0, 0, 0]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY)], note="no direction: ambient only"),
    PointCase("denormal normal", ON_AXIS, [[1e-40, 0, 0]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY)], note="below 1e-30 counts as zero in every build"),
    PointCase("tiny normal 1e-20", ON_AXIS, [[0, 0, 1e-20]], (_light((0, 0, 0)),),
              expect=[grey(HEAD_ON)], note="short but representable: a full direction"),
    PointCase("normal away from the eye", ON_AXIS, [[0, 0, -1]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY)], note="silhouette normal: light on the eye side, L.N = -1"),
    PointCase("light at the surface point", ON_AXIS, FACING, (_light((0, 0, -5)),),
              expect=[grey(HEAD_ON)], note="d = 0: L = N, attenuation 1/kc"),
    PointCase("light at the eye", [[1, 2, -5], [0, 0, -5]], [[0, 0, 1], [0, 0, 1]], (_light((0, 0, 0)),),
              expect=None),
    PointCase("L = -E (half vector undefined)", ON_AXIS, [[0, 0, -1]], (_light((0, 0, -10)),),
              expect=[grey(AMBIENT_ONLY + 0.6)], note="L.N = 1, diffuse lit, no specular"),
    PointCase("grazing L.N = +1e-7", ON_AXIS, FACING, (PointLight((1.0, 0.0, 1e-7, 0.0)),), material=MATTE,
              expect=[grey(AMBIENT_ONLY + 0.6e-7)], note="diffuse goes to 0 continuously"),
    PointCase("grazing L.N = -1e-7", ON_AXIS, FACING, (PointLight((1.0, 0.0, -1e-7, 0.0)),), material=MATTE,
              expect=[grey(AMBIENT_ONLY)]),
    PointCase("shininess 0 (pow(0, 0))", ON_AXIS, FACING, (_dir_at(80),), material=_shiny(0.0),
              expect=[grey(AMBIENT_ONLY + 0.6 * math.cos(math.radians(80)) + 0.5)],
              note="x^0 = 1 where L.N > 0"),
    PointCase("shininess 1e-6", [[0.5, 0.2, -5], [0, 0, -5]], [[0, 0, 1], [0.3, 0, 1]], (_dir_at(70),),
              material=_shiny(1e-6)),
    PointCase("shininess 1", [[0.5, 0.2, -5], [0, 0, -5]], [[0, 0, 1], [0.3, 0, 1]], (_dir_at(40),),
              material=_shiny(1.0)),
    PointCase("shininess 1e4, N.H = 1", ON_AXIS, FACING, (_light((0, 0, 0)),), material=_shiny(1e4),
              expect=[grey(HEAD_ON)], note="1^beta = 1 exactly"),
    PointCase("shininess 1e6, N.H = 1", ON_AXIS, FACING, (_light((0, 0, 0)),), material=_shiny(1e6),
              expect=[grey(HEAD_ON)]),
    PointCase("shininess 1e6, N.H = cos 5deg", ON_AXIS, FACING, (_dir_at(10),), material=_shiny(1e6),
              expect=[grey(AMBIENT_ONLY + 0.6 * math.cos(math.radians(10)))], note="underflows to exactly 0"),
    PointCase("spot exponent 0 at cos(phi) = 0", ON_AXIS, FACING, (_spot(90, direction=(1, 0, 0)),),
              expect=[grey(HEAD_ON)], note="on the 90-degree cone: inside, 0^0 = 1"),
    PointCase("spot cutoff 0, on the axis", ON_AXIS, FACING, (_spot(0, exponent=3),),
              expect=[grey(HEAD_ON)]),
    PointCase("spot cutoff 0, off the axis", [[0.01, 0, -5]], FACING, (_spot(0, exponent=3),),
              expect=[grey(AMBIENT_ONLY)]),
    PointCase("spot cutoff 90", [[3, 0, -5], [0, 0, -3]], [[0, 0, 1], [0, 0, -1]], (_spot(90, exponent=2),),
              expect=None, note="second point is behind the spot: outside"),
    PointCase("spot cutoff 180 = point light", ON_AXIS, FACING, (_spot(180, direction=(1, 0, 0), exponent=50),),
              expect=[grey(HEAD_ON)]),
    PointCase("point exactly on the cutoff", [[math.sqrt(3), 0, -5]], FACING, (_spot(60, exponent=1),),
              material=MATTE, expect=[grey(AMBIENT_ONLY + 0.6 * 0.5 * 0.5)],
              note="cos(phi) = cos 60 = 0.5: inside; spot 0.5, L.N 0.5"),
    PointCase("huge kq", ON_AXIS, FACING, (_light((0, 0, -4), attenuation=(1, 0, 1e30)),),
              expect=[grey(AMBIENT_ONLY)], note="att = 1e-30"),
    PointCase("d -> 0 with kc = 0", ON_AXIS, FACING, (_light((0, 0, -5), attenuation=(0, 1, 0)),),
              expect=[grey(AMBIENT_ONLY + 1.1e6)], note="denominator floored at 1e-6"),
    PointCase("d = 2^-10 with kc = 0", ON_AXIS, FACING, (_light((0, 0, -5 + 2.0 ** -10), attenuation=(0, 1, 0)),),
              expect=[grey(AMBIENT_ONLY + 1.1 * 1024)], note="att = 1/d (d exact in float32)"),
    PointCase("coordinates 1e6", _FAR6[0], _FAR6[1], (_light((1e6 + 3, 1e6 - 2, -1e6 + 4)),), expect=None),
    PointCase("coordinates 1.6e7", _FAR7[0], _FAR7[1], (_light((1.6e7 + 3, 1.6e7 - 2, -1.6e7 + 4)),),
              expect=None),
)
