"""Meshes to and from pyvista, and mesh files (PLY, OBJ, STL, VTK, VTP, ...).

``Mesh.from_pyvista``, ``Mesh.to_pyvista`` and ``Mesh.read`` are these
functions.  Polygons are triangulated by VTK, but each polygon's own Newell
normal is kept for flat shading: a quad stays one flat face, however VTK
splits it.
"""
from __future__ import annotations

import os
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from . import normals as _normals
from .errors import ValidationError

#: Name of the cell array that carries the source polygon id through triangulation.
_CELL_ID = "clshade_source_cell"

#: File extensions pyvista reads that the tests cover; pyvista reads more (see pyvista.read).
COMMON_EXTENSIONS = (".ply", ".obj", ".stl", ".vtk", ".vtp", ".vtu")


@contextmanager
def _quiet_vtk():
    """Silence VTK's error and warning printing (the caller reports failures itself)."""
    from vtkmodules.vtkCommonCore import vtkObject
    previous = vtkObject.GetGlobalWarningDisplay()
    vtkObject.GlobalWarningDisplayOff()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        vtkObject.SetGlobalWarningDisplay(previous)


def _cell_array(cells) -> tuple[np.ndarray, np.ndarray]:
    """(offsets (n + 1,), connectivity) int64 of a vtkCellArray."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    if cells is None or cells.GetNumberOfCells() == 0:
        return np.zeros(1, np.int64), np.zeros(0, np.int64)
    return (vtk_to_numpy(cells.GetOffsetsArray()).astype(np.int64),
            vtk_to_numpy(cells.GetConnectivityArray()).astype(np.int64))


def polygon_newell_normals(points: np.ndarray, offsets: np.ndarray, connectivity: np.ndarray) -> np.ndarray:
    """Newell normals of polygons with any number of corners, unit length.

    points: (N, 3) float64; offsets: (P + 1,) int start of each polygon in
    connectivity (VTK's layout); connectivity: (offsets[-1],) int point ids.
    Returns (P, 3) float64; zero for polygons with no area (or fewer than 3
    corners).  As for triangles (clshade.normals), corners are taken relative
    to each polygon's first corner so that far-from-origin meshes stay exact.
    """
    count = np.diff(offsets)
    n_poly = count.size
    out = np.zeros((n_poly, 3))
    ok = count >= 3
    if not np.any(ok):
        return out
    poly_of_corner = np.repeat(np.arange(n_poly), count)
    first = points[connectivity[offsets[:-1][poly_of_corner]]]
    p = points[connectivity] - first
    # index of the next corner, wrapping round within each polygon
    nxt = np.arange(connectivity.size) + 1
    last = offsets[1:] - 1
    nxt[last[count > 0]] = offsets[:-1][count > 0]
    q = p[nxt]
    d, s = p - q, p + q
    terms = np.stack([d[:, 1] * s[:, 2], d[:, 2] * s[:, 0], d[:, 0] * s[:, 1]], axis=1)
    sums = np.zeros((n_poly, 3))
    np.add.at(sums, poly_of_corner, terms)
    out[ok] = sums[ok]
    return _normals.unit_rows(out)


def _surface(data):
    """A pyvista.PolyData surface of any pyvista/VTK dataset (or None if not one)."""
    import pyvista as pv
    if isinstance(data, pv.MultiBlock):
        data = data.combine()
    elif not isinstance(data, pv.DataSet):
        try:
            data = pv.wrap(data)
        except Exception:
            return None
        if not isinstance(data, pv.DataSet):
            return None
    if not isinstance(data, pv.PolyData):
        with _quiet_vtk():        # also pyvista's notice about extract_surface's future default
            data = data.extract_surface()
    return data


def from_pyvista(cls, polydata, *, keep_normals: bool = False):
    """Mesh of a pyvista (or VTK) dataset.

    polydata: a pyvista.PolyData, any other pyvista.DataSet (its outer surface
    is taken), a pyvista.MultiBlock (combined) or a raw VTK data object.
    Polygons and triangle strips are triangulated; vertices and lines are
    dropped.  Each triangle gets the Newell normal of the polygon it came from
    as its flat-shading face normal (Mesh(face_normals=...)), so a quad is
    one flat face.

    keep_normals: if True, the dataset's point normals (its active normals,
    or an array called "Normals") become the mesh's vertex_normals (N, 3)
    instead of Gouraud's averages, and cell normals, if present, become the
    face normals; it is an error to ask for point normals the dataset lacks.
    """
    surf = _surface(polydata)
    if surf is None:
        raise ValidationError(f"polydata: expected a pyvista or VTK dataset, got {type(polydata).__name__}")
    points = np.asarray(surf.points, dtype=np.float64)
    n_verts, n_lines = surf.GetNumberOfVerts(), surf.GetNumberOfLines()
    n_polys, n_strips = surf.GetNumberOfPolys(), surf.GetNumberOfStrips()
    if n_polys + n_strips == 0:
        raise ValidationError(f"polydata: the dataset has no polygons to render "
                              f"({surf.n_points} points, {n_verts} vertex cells, {n_lines} lines)")

    vertex_normals = None
    cell_normals = None
    if keep_normals:
        vertex_normals = surf.point_data.active_normals
        if vertex_normals is None and "Normals" in surf.point_data:
            vertex_normals = surf.point_data["Normals"]
        if vertex_normals is None:
            raise ValidationError("keep_normals: the dataset has no point normals to keep "
                                  "(compute them with polydata.compute_normals() or pass keep_normals=False)")
        vertex_normals = np.asarray(vertex_normals, dtype=np.float64)
        cells = surf.cell_data.active_normals
        if cells is None and "Normals" in surf.cell_data:
            cells = surf.cell_data["Normals"]
        if cells is not None and np.asarray(cells).shape == (surf.n_cells, 3):
            cell_normals = np.asarray(cells, dtype=np.float64)

    offsets, connectivity = _cell_array(surf.GetPolys())
    has_polygons = bool(np.any(np.diff(offsets) > 3))

    # Triangulate a copy that carries each cell's id, so every triangle knows its polygon.
    work = surf.copy(deep=False)
    work.clear_data()
    work.cell_data[_CELL_ID] = np.arange(surf.n_cells, dtype=np.int64)
    with _quiet_vtk():
        tri = work.triangulate(pass_verts=False, pass_lines=False)
    faces = np.asarray(tri.faces).reshape(-1, 4)
    if faces.size == 0:
        raise ValidationError("polydata: the dataset's polygons triangulate to nothing (all degenerate)")
    if not np.all(faces[:, 0] == 3):
        raise ValidationError("polydata: triangulation left non-triangle cells")  # pragma: no cover
    faces = faces[:, 1:]
    source = np.asarray(tri.cell_data[_CELL_ID], dtype=np.int64)
    if np.asarray(tri.points).shape != points.shape:   # VTK keeps the points; make sure
        points = np.asarray(tri.points, dtype=np.float64)  # pragma: no cover

    face_normals = None
    if cell_normals is not None:
        face_normals = cell_normals[source]
    elif has_polygons:
        # polys are numbered after verts and lines; strips after polys (VTK's order)
        poly_index = source - n_verts - n_lines
        from_poly = (poly_index >= 0) & (poly_index < n_polys)
        # only needed (and only paid for: it holds every corner several times) with real polygons
        poly_normals = polygon_newell_normals(points, offsets, connectivity)
        own = _normals.newell_face_normals(points, faces)
        face_normals = own.copy()
        taken = poly_normals[np.where(from_poly, poly_index, 0)]
        usable = from_poly & np.any(taken != 0, axis=1)   # a self-cancelling polygon keeps its own
        face_normals[usable] = taken[usable]
    return cls(points, faces, vertex_normals=vertex_normals, face_normals=face_normals)


def to_pyvista(mesh, *, normals: bool = True):
    """The mesh as a pyvista.PolyData of triangles.

    points: (N, 3) float64; faces: VTK's [3, i, j, k, ...] layout.  With
    normals (the default) the point data "Normals" holds mesh.vertex_normals
    (N, 3) and the cell data "Normals" holds mesh.face_normals (M, 3), both
    float64, so ``Mesh.from_pyvista(pd, keep_normals=True)`` gives the mesh back.
    """
    import pyvista as pv
    faces = np.hstack([np.full((mesh.n_faces, 1), 3, dtype=np.int64), mesh.faces.astype(np.int64)])
    pd = pv.PolyData(np.array(mesh.vertices, dtype=np.float64), faces.reshape(-1))
    if normals:
        pd.point_data["Normals"] = mesh.vertex_normals
        pd.cell_data["Normals"] = mesh.face_normals
        pd.point_data.active_normals_name = "Normals"
    return pd


def read(cls, path, *, keep_normals: bool = False):
    """Read a mesh file through pyvista: PLY, OBJ, STL, VTK, VTP, VTU and what else pyvista reads.

    path: str or os.PathLike.  keep_normals: as for from_pyvista (files that
    store normals, e.g. PLY nx/ny/nz or OBJ vn, keep them).
    Raises FileNotFoundError for a missing file, ValidationError for a file
    that is not a mesh pyvista can read or that has no polygons.
    """
    import pyvista as pv
    if not isinstance(path, (str, os.PathLike)):
        raise ValidationError(f"path: expected a file path (str or os.PathLike), got {type(path).__name__}")
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"path: no such mesh file: {str(p)!r}")
    if p.is_dir():
        raise ValidationError(f"path: expected a mesh file, got a directory: {str(p)!r}")
    try:
        with _quiet_vtk():
            data = pv.read(str(p))
    except Exception as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValidationError(f"path: cannot read {str(p)!r} as a mesh ({first}); pyvista reads e.g. "
                              f"{', '.join(COMMON_EXTENSIONS)}") from None
    try:
        return from_pyvista(cls, data, keep_normals=keep_normals)
    except ValidationError as exc:
        msg = str(exc)
        if msg.startswith("polydata: "):
            msg = msg[len("polydata: "):]
        if msg.startswith("keep_normals: "):
            raise ValidationError(f"keep_normals: {p.name}: {msg[len('keep_normals: '):]}") from None
        # the file parsed: bad values are the data's, not a sign of a wrong format
        hint = "" if "finite" in msg else f" (is it a valid {p.suffix.lstrip('.').upper() or 'mesh'} file?)"
        raise ValidationError(f"path: {str(p)!r} holds no usable mesh: {msg}{hint}") from None
