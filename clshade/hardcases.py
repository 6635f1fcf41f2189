"""The catalogue of numerically hard inputs and their agreed answers.

Each PointCase is a set of eye-space points with normals, a material and
lights, fed to the lighting (``Renderer.shade_points`` and
``reference.shade_points``).  ``expect`` is the answer the numerical contract
fixes, derived by hand from the equations (never computed by clshade): a
number worked out in the case, or for multi-point cases the equations
written out in plain Python (_by_hand).  Every case has one (the tests
check), so a mistake shared by the kernel and the float64 reference shows.  The test suite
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


def _norm(v):
    length = math.sqrt(sum(c * c for c in v))
    return [c / length for c in v]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _by_hand(p, n, light, beta, spot=1.0, ka=0.1, kd=0.6, ks=0.5, ia=0.2):
    """Grey value at eye-space point p (normal n) under one point light at
    `light` (kc = 1, white), Blinn-Phong, written out from the equations in
    plain Python: ka Ia + spot (kd max(L.N, 0) + ks max(N.H, 0)^beta [L.N > 0])."""
    N, L, E = _norm(n), _norm([a - b for a, b in zip(light, p)]), _norm([-c for c in p])
    ln = _dot(L, N)
    H = _norm([a + b for a, b in zip(L, E)])
    spec = ks * max(_dot(N, H), 0.0) ** beta if ln > 0 else 0.0
    return ka * ia + spot * (kd * max(ln, 0.0) + spec)


def _dir_by_hand(p, n, angle_deg, beta):
    """The same for a directional light at angle_deg from +z in the xz plane."""
    t = math.radians(angle_deg)
    N, L, E = _norm(n), [math.sin(t), 0.0, math.cos(t)], _norm([-c for c in p])
    ln = _dot(L, N)
    H = _norm([a + b for a, b in zip(L, E)])
    spec = 0.5 * max(_dot(N, H), 0.0) ** beta if ln > 0 else 0.0
    return AMBIENT_ONLY + 0.6 * max(ln, 0.0) + spec


def _spot90_first_point():
    # p = (3, 0, -5) under the spot at (0, 0, -4) pointing down -z: L = (-3, 0, 1) / sqrt 10,
    # cos(phi) = -L.D = 1 / sqrt 10 (inside the 90-degree cone), spot = cos(phi)^2 = 0.1
    return _by_hand([3, 0, -5], [0, 0, 1], [0, 0, -4], 20, spot=0.1)


def _far_by_hand(grid, light):
    pts, nrm = grid
    return [grey(_by_hand(p, n, light, 20)) for p, n in zip(pts, nrm)]

CASES: tuple = (
    PointCase("zero-length normal", ON_AXIS, [[0, 0, 0]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY)], note="no direction: ambient only"),
    PointCase("denormal normal", ON_AXIS, [[0, 0, 1e-40]], (_light((0, 0, 0)),),
              expect=[grey(HEAD_ON)], note="not zero: its direction (made unit length on the host, "
                                           "scaled by its largest component first)"),
    PointCase("tiny normal 1e-20", ON_AXIS, [[0, 0, 1e-20]], (_light((0, 0, 0)),),
              expect=[grey(HEAD_ON)], note="short but representable: a full direction"),
    PointCase("normal away from the eye", ON_AXIS, [[0, 0, -1]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY)], note="silhouette normal: light on the eye side, L.N = -1"),
    PointCase("light at the surface point", ON_AXIS, FACING, (_light((0, 0, -5)),),
              expect=[grey(HEAD_ON)], note="d = 0: L = N, attenuation 1/kc"),
    PointCase("light at the eye", [[1, 2, -5], [0, 0, -5]], [[0, 0, 1], [0, 0, 1]], (_light((0, 0, 0)),),
              expect=[grey(AMBIENT_ONLY + 0.6 * 5 / math.sqrt(30) + 0.5 * (5 / 6) ** 10), grey(HEAD_ON)],
              note="L = E = H = -p / |p|: L.N = N.H = 5 / sqrt 30 at (1, 2, -5)"),
    PointCase("point at the eye", [[0, 0, 0]], FACING, (_dir_at(60),),
              expect=[grey(AMBIENT_ONLY + 0.6 * 0.5 + 0.5 * math.cos(math.radians(30)) ** 20)],
              note="E = N: H halfway between L (60 degrees) and N, N.H = cos 30"),
    PointCase("point at the eye, phong", [[0, 0, 0]], FACING, (_dir_at(60),), specular="phong",
              expect=[grey(AMBIENT_ONLY + 0.6 * 0.5 + 0.5 * 0.5 ** 20)],
              note="E = N: R mirrors L to -60 degrees, R.E = cos 60"),
    PointCase("L = -E (half vector undefined)", ON_AXIS, [[0, 0, -1]], (_light((0, 0, -10)),),
              expect=[grey(AMBIENT_ONLY + 0.6)], note="L.N = 1, diffuse lit, no specular"),
    PointCase("L = -E at shininess 0", ON_AXIS, [[0, 0, -1]], (_light((0, 0, -10)),), material=_shiny(0.0),
              expect=[grey(AMBIENT_ONLY + 0.6)], note="no half vector, so no specular even though x^0 = 1"),
    PointCase("L = -E at shininess 0, phong", ON_AXIS, [[0, 0, -1]], (_light((0, 0, -10)),), material=_shiny(0.0),
              specular="phong", expect=[grey(HEAD_ON)],
              note="R = 2 (L.N) N - L = -E is defined: R.E = -1 clamps to 0, and 0^0 = 1"),
    PointCase("L.N < 0 with N.H > 0", ON_AXIS, FACING, (_dir_at(100),), material=_shiny(1.0),
              expect=[grey(AMBIENT_ONLY)], note="H at 50 degrees (N.H = 0.64), but L.N < 0: ambient only"),
    PointCase("L.N < 0 at shininess 0, phong", ON_AXIS, FACING, (_dir_at(100),), material=_shiny(0.0),
              specular="phong", expect=[grey(AMBIENT_ONLY)], note="R.E clamps to 0, 0^0 = 1, but L.N < 0"),
    PointCase("L.N < 0 at shininess 0, blinn", ON_AXIS, FACING, (_dir_at(100),), material=_shiny(0.0),
              expect=[grey(AMBIENT_ONLY)]),
    PointCase("range window with attenuation and ambient", ON_AXIS, FACING,
              (_light((0, 0, -4), attenuation=(1, 0.5, 0), range=2.0),),
              expect=[grey((15 / 16) ** 2 * (AMBIENT_ONLY + (0.6 + 0.5) / 1.5))],
              note="d = 1: window (1 - (1/2)^4)^2 on everything, attenuation 1/1.5 on diffuse and specular only"),
    PointCase("grazing L.N = +1e-7", ON_AXIS, FACING, (PointLight((1.0, 0.0, 1e-7, 0.0)),), material=MATTE,
              expect=[grey(AMBIENT_ONLY + 0.6e-7)], note="diffuse goes to 0 continuously"),
    PointCase("grazing L.N = -1e-7", ON_AXIS, FACING, (PointLight((1.0, 0.0, -1e-7, 0.0)),), material=MATTE,
              expect=[grey(AMBIENT_ONLY)]),
    PointCase("shininess 0 (pow(0, 0))", ON_AXIS, FACING, (_dir_at(80),), material=_shiny(0.0),
              expect=[grey(AMBIENT_ONLY + 0.6 * math.cos(math.radians(80)) + 0.5)],
              note="x^0 = 1 where L.N > 0"),
    PointCase("shininess 1e-6", [[0.5, 0.2, -5], [0, 0, -5]], [[0, 0, 1], [0.3, 0, 1]], (_dir_at(70),),
              material=_shiny(1e-6),
              expect=[grey(_dir_by_hand([0.5, 0.2, -5], [0, 0, 1], 70, 1e-6)),
                      grey(_dir_by_hand([0, 0, -5], [0.3, 0, 1], 70, 1e-6))],
              note="(N.H)^1e-6 is within 1e-6 of 1"),
    PointCase("shininess 1", [[0.5, 0.2, -5], [0, 0, -5]], [[0, 0, 1], [0.3, 0, 1]], (_dir_at(40),),
              material=_shiny(1.0),
              expect=[grey(_dir_by_hand([0.5, 0.2, -5], [0, 0, 1], 40, 1.0)),
                      grey(_dir_by_hand([0, 0, -5], [0.3, 0, 1], 40, 1.0))]),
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
              expect=[grey(_spot90_first_point()), grey(AMBIENT_ONLY)],
              note="first: cos(phi) = 1/sqrt 10, spot 0.1; second point is behind the spot: outside"),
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
    PointCase("coordinates 1e6", _FAR6[0], _FAR6[1], (_light((1e6 + 3, 1e6 - 2, -1e6 + 4)),),
              expect=_far_by_hand(_FAR6, (1e6 + 3, 1e6 - 2, -1e6 + 4))),
    PointCase("coordinates 1.6e7", _FAR7[0], _FAR7[1], (_light((1.6e7 + 3, 1.6e7 - 2, -1.6e7 + 4)),),
              expect=_far_by_hand(_FAR7, (1.6e7 + 3, 1.6e7 - 2, -1.6e7 + 4))),
)
