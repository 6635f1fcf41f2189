"""Built-in meshes: analytic shapes and pyvista's bundled example meshes.

Every name here needs no download.  Meshes are centred at the origin; the
bundled examples are scaled to fit a unit sphere."""
from __future__ import annotations

import numpy as np

from .errors import ValidationError
from .scene import Mesh


def sphere(radius: float = 1.0, theta: int = 64, phi: int = 32) -> Mesh:
    """UV sphere with theta x phi segments, analytic (exact) vertex normals."""
    import pyvista as pv
    data = pv.Sphere(radius=radius, theta_resolution=theta, phi_resolution=phi)
    mesh = Mesh.from_pyvista(data)
    return Mesh(mesh.vertices, mesh.faces, vertex_normals=mesh.vertices / radius)


def torus(ring_radius: float = 1.0, cross_radius: float = 0.35, u: int = 96, v: int = 48) -> Mesh:
    """Torus around the z axis with u x v segments."""
    import pyvista as pv
    data = pv.ParametricTorus(ringradius=ring_radius, crosssectionradius=cross_radius,
                              u_res=u, v_res=v, w_res=1)
    data = data.clean()
    return Mesh.from_pyvista(data)


def plane(size: float = 1.0, resolution: int = 1) -> Mesh:
    """Square in the xz plane (normal +y), size x size, resolution^2 quads."""
    import pyvista as pv
    data = pv.Plane(center=(0, 0, 0), direction=(0, 1, 0), i_size=size, j_size=size,
                    i_resolution=resolution, j_resolution=resolution)
    return Mesh.from_pyvista(data)


def cube(size: float = 1.0, crease_angle: float = 30.0) -> Mesh:
    """Axis-aligned cube, its vertices split at edges sharper than
    crease_angle degrees (Mesh.with_creases): below 90, a vertex per face
    corner, each face exactly flat; the split cube is still closed, so its
    hidden back faces are skipped."""
    import pyvista as pv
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
