"""Built-in meshes: analytic shapes and pyvista's bundled example meshes.

Every name here needs no download.  Meshes are centred at the origin; the
bundled examples are scaled to fit a unit sphere."""
from __future__ import annotations

import numpy as np

from .errors import ValidationError
from .scene import Mesh


#: Most triangles a built-in mesh may have: about 3 GiB of mesh, normals and
#: VTK's copies while it is made (some 64 bytes per triangle, several times over).
MAX_TRIANGLES = 2 * 10 ** 7
#: Largest segment count of any one argument (VTK keeps them in int).
MAX_SEGMENTS = 10 ** 6


def _segments(shape: str, **counts) -> None:
    """Raise ValidationError unless every count is an integer in [minimum,
    MAX_SEGMENTS] and the triangles they make (2 per pair of segments) stay
    within MAX_TRIANGLES: checked before VTK allocates anything, where a
    huge count would end the process (std::bad_alloc) or overflow C int."""
    for name, (value, minimum) in counts.items():
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ValidationError(f"{name}: expected an integer number of segments, got {type(value).__name__} "
                                  f"{value!r}")
        if not minimum <= value <= MAX_SEGMENTS:
            raise ValidationError(f"{name}: expected {minimum} to {MAX_SEGMENTS} segments, got {value}")
    values = [int(v) for v, _ in counts.values()]
    triangles = 2 * int(np.prod(values)) if len(values) > 1 else 2 * values[0] ** 2
    if triangles > MAX_TRIANGLES:
        listing = ", ".join(f"{n} = {int(v)}" for n, (v, _) in counts.items())
        raise ValidationError(f"{', '.join(counts)}: a {shape} with {listing} has about {triangles:.3g} triangles "
                              f"(some {triangles * 64 / 2 ** 30:.1f} GiB), over the {MAX_TRIANGLES:.0e} a "
                              f"built-in mesh may have; use fewer segments")


def _size(name: str, value) -> float:
    from . import validate as v
    return v.scalar(name, value, minimum=0.0, exclusive_minimum=True, maximum=v.MAX_COORDINATE)


def sphere(radius: float = 1.0, theta: int = 64, phi: int = 32) -> Mesh:
    """UV sphere with theta x phi segments, analytic (exact) vertex normals."""
    import pyvista as pv
    radius = _size("radius", radius)
    _segments("sphere", theta=(theta, 3), phi=(phi, 3))
    data = pv.Sphere(radius=radius, theta_resolution=theta, phi_resolution=phi)
    mesh = Mesh.from_pyvista(data)
    return Mesh(mesh.vertices, mesh.faces, vertex_normals=mesh.vertices / radius)


def torus(ring_radius: float = 1.0, cross_radius: float = 0.35, u: int = 96, v: int = 48) -> Mesh:
    """Torus around the z axis with u x v segments."""
    import pyvista as pv
    ring_radius, cross_radius = _size("ring_radius", ring_radius), _size("cross_radius", cross_radius)
    _segments("torus", u=(u, 3), v=(v, 3))
    data = pv.ParametricTorus(ringradius=ring_radius, crosssectionradius=cross_radius,
                              u_res=u, v_res=v, w_res=1)
    data = data.clean()
    return Mesh.from_pyvista(data)


def plane(size: float = 1.0, resolution: int = 1) -> Mesh:
    """Square in the xz plane (normal +y), size x size, resolution^2 quads."""
    import pyvista as pv
    size = _size("size", size)
    _segments("plane", resolution=(resolution, 1))
    data = pv.Plane(center=(0, 0, 0), direction=(0, 1, 0), i_size=size, j_size=size,
                    i_resolution=resolution, j_resolution=resolution)
    return Mesh.from_pyvista(data)


def cube(size: float = 1.0, crease_angle: float = 30.0) -> Mesh:
    """Axis-aligned cube, its vertices split at edges sharper than
    crease_angle degrees (Mesh.with_creases): below 90, a vertex per face
    corner, each face exactly flat; the split cube is still closed, so its
    hidden back faces are skipped."""
    import pyvista as pv
    size = _size("size", size)
    return Mesh.from_pyvista(pv.Cube(x_length=size, y_length=size, z_length=size), crease_angle=crease_angle)


#: Crease angle (degrees) of each bundled mesh; None: averaged normals everywhere.
#: The nut is machined: flat faces meeting at 60-90 degree edges.
BUNDLED_CREASES = {"airplane": None, "ant": None, "nut": 30.0}


def bundled(name: str, crease_angle="default") -> Mesh:
    """One of pyvista's bundled example meshes (airplane, ant, nut), fitted to
    a unit sphere.  crease_angle: "default" (BUNDLED_CREASES), None (no
    split) or degrees for Mesh.with_creases."""
    from pyvista import examples
    loaders = {"airplane": examples.load_airplane, "ant": examples.load_ant, "nut": examples.load_nut}
    if name not in loaders:
        raise ValidationError(f"name: expected one of {', '.join(sorted(loaders))}, got {name!r}")
    mesh = Mesh.from_pyvista(loaders[name]())
    centre = (mesh.vertices.max(axis=0) + mesh.vertices.min(axis=0)) / 2
    radius = np.max(np.linalg.norm(mesh.vertices - centre, axis=1))
    # a uniform scale and a shift leave normals as they are: keep the polygons' normals
    mesh = Mesh((mesh.vertices - centre) / radius, mesh.faces, face_normals=mesh.face_normals)
    if isinstance(crease_angle, str) and crease_angle == "default":
        crease_angle = BUNDLED_CREASES[name]
    return mesh if crease_angle is None else mesh.with_creases(crease_angle)


BUILTIN = {"sphere": sphere, "torus": torus, "plane": plane, "cube": cube,
           "airplane": lambda: bundled("airplane"), "ant": lambda: bundled("ant"),
           "nut": lambda crease_angle=BUNDLED_CREASES["nut"]: bundled("nut", crease_angle)}
