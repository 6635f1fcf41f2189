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
from . import validate as v
from .errors import ValidationError

#: Name of the cell array that carries the source polygon id through triangulation.
_CELL_ID = "clshade_source_cell"

#: File extensions pyvista reads that the tests cover; pyvista reads more (see pyvista.read).
COMMON_EXTENSIONS = (".ply", ".obj", ".stl", ".vtk", ".vtp", ".vtu")


@contextmanager
def _quiet_vtk():
    """Silence VTK's error and warning printing, its output window's and its
    logger's (the WARN| and ERR| lines): the caller reports failures itself."""
    from vtkmodules.vtkCommonCore import vtkLogger, vtkObject
    previous = vtkObject.GetGlobalWarningDisplay()
    verbosity = vtkLogger.GetCurrentVerbosityCutoff()
    vtkObject.GlobalWarningDisplayOff()
    vtkLogger.SetStderrVerbosity(vtkLogger.VERBOSITY_OFF)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            yield
    finally:
        vtkObject.SetGlobalWarningDisplay(previous)
        vtkLogger.SetStderrVerbosity(verbosity)


#: Bytes of one value of each PLY scalar type in a binary file.
_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}
#: Largest element count clshade reads from a header: VTK keeps counts in int.
_MAX_COUNT = 2 ** 31 - 1


def check_counts(path: Path) -> None:
    """Raise ValidationError when a PLY or binary STL file's header promises
    more elements than the file's size can hold (or a negative count).

    VTK trusts these counts: it allocates for them before reading, and a
    crafted header (element vertex 2147483648, or -5) ends the process
    (std::bad_alloc, length_error, a segfault) instead of raising.  Each PLY
    element needs at least 2 bytes per property in ASCII ("0 ") and the sum
    of its scalar sizes (a list's count, for lists) in binary; a binary STL
    is exactly 84 + 50 bytes per triangle."""
    suffix = path.suffix.lower()
    size = path.stat().st_size
    if suffix == ".ply":
        _check_ply(path, size)
    elif suffix == ".stl":
        with open(path, "rb") as f:
            head = f.read(84)
        if len(head) == 84 and not head[:5].lower() == b"solid":
            n = int.from_bytes(head[80:84], "little")
            if 84 + 50 * n > size:
                raise ValidationError(f"path: {path.name}: its header promises {n} triangles, more than its "
                                      f"{size} bytes hold (a binary STL needs 84 + 50 per triangle)")


def _check_ply(path: Path, size: int) -> None:
    with open(path, "rb") as f:
        header = f.read(1 << 16)
    end = header.find(b"end_header")
    if not header.startswith(b"ply") or end < 0:
        return                       # not a PLY header VTK could act on: let its reader say so
    lines = header[:end].decode("ascii", "replace").splitlines()
    fmt = next((ln.split()[1] for ln in lines if ln.startswith("format") and len(ln.split()) > 1), "ascii")
    elements = []                    # [name, count, minimum bytes per element]
    for line in lines:
        words = line.split()
        if not words:
            continue
        if words[0] == "element" and len(words) >= 3:
            try:
                count = int(words[2])
            except ValueError:
                raise ValidationError(f"path: {path.name}: element {words[1]!r} has count {words[2]!r}, "
                                      "expected a whole number") from None
            if not 0 <= count <= _MAX_COUNT:
                raise ValidationError(f"path: {path.name}: element {words[1]!r} has count {count}, expected "
                                      f"0 to {_MAX_COUNT}")
            elements.append([words[1], count, 0])
        elif words[0] == "property" and elements:
            if fmt == "ascii":
                elements[-1][2] += 2
            elif words[1:2] == ["list"]:
                elements[-1][2] += _PLY_SIZES.get(words[2] if len(words) > 2 else "", 1)
            else:
                elements[-1][2] += _PLY_SIZES.get(words[1] if len(words) > 1 else "", 1)
    body = size - (end + len(b"end_header"))
    need = sum(count * max(per, 1) for _, count, per in elements)
    if need > body:
        listing = ", ".join(f"{count} {name}" for name, count, _ in elements)
        raise ValidationError(f"path: {path.name}: its header promises {listing}, which need at least {need} "
                              f"bytes; the file has {max(body, 0)} after its header")
    if fmt in ("binary_little_endian", "binary_big_endian"):
        _check_ply_binary(path, header[:end].decode("ascii", "replace"), end, fmt)
    elif fmt == "ascii":
        _check_ply_ascii(path, header[:end].decode("ascii", "replace"), end)


def _check_ply_ascii(path: Path, header_text: str, end: int) -> None:
    """As _check_ply_binary, for an ASCII PLY: its numbers as one array,
    walked element by element (lists of one length at once)."""
    text = path.read_bytes()[end + len(b"end_header"):].decode("ascii", "replace")
    with warnings.catch_warnings():
        # numpy's C parser (stops at the first token that is not a number:
        # the walk then finds the file short, which VTK would refuse anyway)
        warnings.simplefilter("ignore", DeprecationWarning)
        values = np.fromstring(text, dtype=np.float64, sep=" ")
    elements = _ply_elements(header_text)
    n_vertices = next((count for name, count, _ in elements if name == "vertex"), None)
    pos = 0
    for _, count, props in elements:
        if all(c is None for _, _, c in props):
            pos += count * len(props)
            continue
        # fast path: every list as long as in the element's first item
        probe, where = pos, []
        for pname, _, c in props:
            if c is None:
                probe += 1
                continue
            if probe >= values.size:
                raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
            k = int(values[probe])
            where.append((pname, probe - pos, k))
            probe += 1 + max(k, 0)
        stride = probe - pos
        rows = None
        if count and pos + stride * count <= values.size:
            rows = values[pos:pos + stride * count].reshape(count, stride)
            if not all(np.all(rows[:, at] == k) for _, at, k in where):
                rows = None
        if rows is not None:
            for pname, at, k in where:
                if pname in ("vertex_indices", "vertex_index") and k > 0:
                    _check_indices(path, rows[:, at + 1:at + 1 + k], n_vertices)
            pos += stride * count
            continue
        for _ in range(count):       # item by item (mixed polygon sizes)
            for pname, _, c in props:
                if c is None:
                    pos += 1
                    continue
                if pos >= values.size:
                    raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
                k = int(values[pos])
                if k < 0 or pos + 1 + k > values.size:
                    raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
                if pname in ("vertex_indices", "vertex_index"):
                    _check_indices(path, values[pos + 1:pos + 1 + k], n_vertices)
                pos += 1 + k
    if pos > values.size:
        raise ValidationError(f"path: {path.name}: its elements need {pos} numbers, the file holds {values.size}")


def _check_indices(path: Path, values: np.ndarray, n_vertices) -> None:
    if n_vertices is not None and values.size and (values.min() < 0 or values.max() >= n_vertices):
        raise ValidationError(f"path: {path.name}: a face names a vertex that is not there "
                              f"(indices must lie in [0, {n_vertices}))")


def _ply_elements(header_text: str) -> list:
    """[(name, count, [(property name, type, list count type or None)])] of a PLY header."""
    out = []
    for line in header_text.splitlines():
        words = line.split()
        if words[:1] == ["element"] and len(words) >= 3:
            out.append((words[1], int(words[2]), []))
        elif words[:1] == ["property"] and out:
            if words[1:2] == ["list"] and len(words) >= 5:
                out[-1][2].append((words[4], words[3], words[2]))
            elif len(words) >= 3:
                out[-1][2].append((words[2], words[1], None))
    return out


def _check_ply_binary(path: Path, header_text: str, end: int, fmt: str) -> None:
    """Walk a binary PLY's elements: raise ValidationError where a list runs
    past the end of the file or a face's vertex index is not a vertex (VTK's
    reader trusts both, and crashes).  Elements whose lists all have the same
    length (triangles) are checked with numpy at once; others item by item."""
    data = np.fromfile(path, dtype=np.uint8)
    start = end + len(b"end_header")
    while start < data.size and data[start] in (ord("\r"), ord("\n")):
        start += 1
        if data[start - 1] == ord("\n"):
            break
    order = "<" if fmt == "binary_little_endian" else ">"
    kinds = {"char": "i1", "uchar": "u1", "int8": "i1", "uint8": "u1", "short": "i2", "ushort": "u2", "int16": "i2",
             "uint16": "u2", "int": "i4", "uint": "u4", "int32": "i4", "uint32": "u4", "float": "f4",
             "float32": "f4", "double": "f8", "float64": "f8"}
    elements = _ply_elements(header_text)
    n_vertices = next((count for name, count, _ in elements if name == "vertex"), None)
    pos = start
    for name, count, props in elements:
        if any(kinds.get(t) is None or (c is not None and kinds.get(c) is None) for _, t, c in props):
            return                   # a type VTK does not know either: its reader refuses the file
        if all(c is None for _, _, c in props):
            pos += count * sum(_PLY_SIZES[t] for _, t, _ in props)
            continue
        pos = _walk_lists(path, data, pos, count, props, kinds, order, n_vertices)
    if pos > data.size:
        raise ValidationError(f"path: {path.name}: its elements run {pos - data.size} bytes past the end of "
                              "the file (truncated or a wrong count)")


def _walk_lists(path, data, pos, count, props, kinds, order, n_vertices) -> int:
    """pos after count elements with list properties, from pos in data; checks vertex indices."""
    def dt(t):
        return np.dtype(order + kinds[t])

    def bad_index(values):
        return n_vertices is not None and values.size and (values.min() < 0 or values.max() >= n_vertices)

    # fast path: every list of the element as long as in its first item
    probe, lengths = pos, []
    for _, t, c in props:
        if c is None:
            probe += dt(t).itemsize
            lengths.append(None)
            continue
        if probe + dt(c).itemsize > data.size:
            raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
        k = int(data[probe:probe + dt(c).itemsize].view(dt(c))[0])
        lengths.append(k)
        probe += dt(c).itemsize + k * dt(t).itemsize
    stride = probe - pos
    if count and stride > 0 and pos + stride * count <= data.size:
        rows = data[pos:pos + stride * count].reshape(count, stride)
        offset, uniform = 0, True
        for (pname, t, c), k in zip(props, lengths):
            if c is None:
                offset += dt(t).itemsize
                continue
            n_c = dt(c).itemsize
            if not np.all(rows[:, offset:offset + n_c] == rows[0, offset:offset + n_c]):
                uniform = False
                break
            if pname in ("vertex_indices", "vertex_index") and k:
                values = np.ascontiguousarray(rows[:, offset + n_c:offset + n_c + k * dt(t).itemsize]).view(dt(t))
                if bad_index(values):
                    raise ValidationError(f"path: {path.name}: a face names a vertex that is not there "
                                          f"(indices must lie in [0, {n_vertices}))")
            offset += n_c + k * dt(t).itemsize
        if uniform:
            return pos + stride * count
    # item by item (mixed polygon sizes)
    for _ in range(count):
        for pname, t, c in props:
            if c is None:
                pos += dt(t).itemsize
                continue
            if pos + dt(c).itemsize > data.size:
                raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
            k = int(data[pos:pos + dt(c).itemsize].view(dt(c))[0])
            pos += dt(c).itemsize
            if k < 0 or pos + k * dt(t).itemsize > data.size:
                raise ValidationError(f"path: {path.name}: a list runs past the end of the file")
            if pname in ("vertex_indices", "vertex_index") and bad_index(data[pos:pos + k * dt(t).itemsize].view(dt(t))):
                raise ValidationError(f"path: {path.name}: a face names a vertex that is not there "
                                      f"(indices must lie in [0, {n_vertices}))")
            pos += k * dt(t).itemsize
    return pos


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


def from_pyvista(cls, polydata, *, keep_normals: bool = False, crease_angle=None):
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

    crease_angle: None, or degrees in [0, 180]: split the vertices where
    faces meet at more than this angle (Mesh.with_creases); it computes its
    own vertex normals, so it cannot be combined with keep_normals.
    """
    keep_normals = v.flag("keep_normals", keep_normals)
    if crease_angle is not None:
        from .creases import check_angle
        check_angle("crease_angle", crease_angle)
        if keep_normals:
            raise ValidationError("crease_angle: computes its own vertex normals; "
                                  "it cannot be combined with keep_normals=True")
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
    mesh = cls(points, faces, vertex_normals=vertex_normals, face_normals=face_normals)
    return mesh if crease_angle is None else mesh.with_creases(crease_angle)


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
    keep_normals = v.flag("keep_normals", keep_normals)
    if not isinstance(path, (str, os.PathLike)):
        raise ValidationError(f"path: expected a file path (str or os.PathLike), got {type(path).__name__}")
    p = Path(path)
    if p.is_symlink() and not p.exists():
        raise ValidationError(f"path: {str(p)!r} is a symbolic link to nothing (dangling, or a loop)")
    if not p.exists():
        raise FileNotFoundError(f"path: no such mesh file: {str(p)!r}")
    if p.is_dir():
        raise ValidationError(f"path: expected a mesh file, got a directory: {str(p)!r}")
    if not p.is_file():
        raise ValidationError(f"path: expected a mesh file, got {str(p)!r}, which is not a regular file "
                              "(a device, pipe or socket)")
    check_counts(p)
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
