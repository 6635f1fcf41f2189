"""Eye-space geometry of a whole scene: every object's mesh transformed by
model-view, concatenated into one vertex and one face list."""
from __future__ import annotations

import functools
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from . import normals, rows_compiled, transforms
from . import validate as v


@dataclass(frozen=True)
class SceneGeometry:
    """All objects of a scene in eye space, float64.

    vertices: (V, 3) eye-space positions; vertex_normals: (V, 3) unit (zero
    where undefined); faces: (F, 3) int32 indices into vertices;
    face_material: (F,) int32 index into materials (one material per object);
    vertex_material: (V,) int32 the same per vertex (objects share no vertices);
    face_normals: (F, 3) unit Newell normals; face_centroids: (F, 3)
    (both computed on first use: only flat shading needs them; face_planes
    makes the two at once, as the kernel reads them), in arrays from `arrays`
    (an ArrayPool) where given;
    materials: tuple of Material, one per object."""
    vertices: np.ndarray
    vertex_normals: np.ndarray
    faces: np.ndarray
    face_material: np.ndarray
    vertex_material: np.ndarray
    materials: tuple
    # per object: (its mesh's model-space face normals (F_k, 3), its eye-space normal matrix (3, 3))
    face_normal_sources: tuple = ()
    # per object: (its mesh's model-space face centroids (F_k, 3), its model-view matrix (4, 4))
    face_centroid_sources: tuple = ()
    # (F,) bool: back faces that cannot be seen (hidden_back_faces), or None
    hidden_faces: np.ndarray | None = None
    # (V, rows_compiled.RECORD_WIDTH) float32 vertex records: vertices (columns
    # 0..2) and vertex_normals (3..5) rounded to float32, then two zeros, made in the
    # passes that made them (what the float lighting kernels read), or None
    vertex_records: np.ndarray | None = None
    # the ArrayPool (clshade.arrays) the per-face rows below come from, or None (new arrays)
    arrays: object = field(default=None, compare=False, repr=False)

    def _face_rows(self) -> np.ndarray:
        """An (F, 3) float64 array for per-face rows: from the pool where there is one (a
        fresh 12 MB array for a 518k-triangle mesh costs its page faults every frame)."""
        shape = (self.n_faces, 3)
        return np.empty(shape) if self.arrays is None else self.arrays.empty(shape, np.float64)

    @cached_property
    def face_normals(self) -> np.ndarray:
        # unit_rows(apply_linear(nm, n)) per object, as one compiled pass into its rows
        # (normals.transform_unit_rows: that composition bit for bit)
        out = self._face_rows()
        at = 0
        for n, nm in self.face_normal_sources:
            normals.transform_unit_rows(nm, n, out=out[at:at + n.shape[0]])
            at += n.shape[0]
        return out

    @cached_property
    def face_centroids(self) -> np.ndarray:
        # the model-space centroids (cached on the mesh) moved by model-view:
        # an affine map keeps centroids, and a frame then gathers no corners
        out = self._face_rows()
        at = 0
        for c, mv in self.face_centroid_sources:
            transforms.apply_rows(mv, c, 3, True, out=out[at:at + c.shape[0]])
            at += c.shape[0]
        return out

    def face_planes(self, dtype) -> tuple:
        """(centroid planes, normal planes): face_centroids and face_normals as
        (3, F) C-contiguous planes of dtype (rows_compiled.planes), what the
        per-point lighting kernel reads, from the geometry's pool.  For large
        meshes the normals and their planes are made beside the centroids and
        theirs (_in_pair), as in eye_space_geometry."""
        return _in_pair(lambda: rows_compiled.planes(self.face_centroids, dtype, self.arrays),
                        lambda: rows_compiled.planes(self.face_normals, dtype, self.arrays),
                        _splits(self.n_faces))

    @property
    def n_vertices(self) -> int:
        return self.vertices.shape[0]

    @property
    def n_faces(self) -> int:
        return self.faces.shape[0]


def _dot3(rows: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """(N,) float64 (x v0 + y v1) + z v2 of rows (N, 3): rows @ vector in a
    fixed order, without BLAS (see clshade.transforms.apply_rows)."""
    return transforms.apply_rows(np.asarray(vector, dtype=np.float64)[None, :], rows, 1, affine=False)[:, 0]


def _near_limit(camera) -> float:
    """The eye-space z beyond which (towards the viewer) a vertex keeps
    hidden_back_faces from proving anything: just short of the near plane."""
    return -camera.near * (1 + 1e-6)


def _eye_positions(model_view: np.ndarray, vertices: np.ndarray, out: np.ndarray, records, near_limit: float,
                   name: str) -> tuple:
    """(eye-space vertices (N, 3) float64 in out, whether any has z above
    near_limit): transforms.apply_rows(model_view, vertices, 3, affine=True),
    checked as validate.bounded_coordinates checks them (ValidationError
    naming `name`).  records: (N, rows_compiled.RECORD_WIDTH) float32 vertex
    records that get the rows rounded to float32 in their position columns
    and zeros in their last two, or None.  Compiled, the checks count in the
    transform's own pass (rows_compiled.eye_points) instead of reading the
    rows twice more."""
    compiled = rows_compiled.for_rows(vertices.shape[0])
    if compiled is None or not out.flags.c_contiguous or out.dtype != np.float64:
        verts = transforms.apply_rows(model_view, vertices, 3, True, out=out)
        v.bounded_coordinates(name, verts)
        if records is not None:
            records[:, rows_compiled.POSITION_COLUMN:rows_compiled.POSITION_COLUMN + 3] = verts
            records[:, 6:] = 0.0
        return verts, bool(verts.shape[0]) and verts[:, 2].max() > near_limit
    p = np.ascontiguousarray(vertices, dtype=np.float64)
    rounded = records is not None
    outside, beyond = compiled.eye_points(np.ascontiguousarray(model_view, np.float64), p.reshape(-1),
                                          out.reshape(-1), records.reshape(-1) if rounded else rows_compiled.NO_RECORDS,
                                          rounded, v.MAX_COORDINATE, near_limit)
    if outside:
        v.bounded_coordinates(name, out)             # raises, with the largest magnitude in its message
    return out, beyond > 0


def hidden_back_faces(mesh, eye_vertices: np.ndarray, model_view: np.ndarray, camera,
                      arrays=None, reaches_near: bool | None = None) -> np.ndarray | None:
    """(F,) bool: the faces of one object that cannot be seen, or None when
    that cannot be proven.

    A face is hidden when its mesh bounds a solid (Mesh.outward_signs),
    the whole mesh lies beyond the near plane (so the viewer is outside the
    solid and nothing of it is clipped away) and the face turns away from
    the viewer: every ray then enters the solid through a front face of the
    same mesh before it can reach such a face.  The image can only differ
    where a back face would have won the depth test by an exact tie, or for
    a mesh that passes through itself with a part turned inside out (not
    checked: Renderer(skip_hidden_faces=False) for such meshes).

    eye_vertices: (N, 3) float64 the mesh's vertices in eye space; model_view:
    (4, 4) the object's model-view matrix; arrays: an ArrayPool for the
    result, or None; reaches_near: whether some eye-space vertex has z above
    _near_limit(camera), when the caller knows (None: found here)."""
    if mesh.outward_planes is None:
        return None
    if reaches_near is None:
        reaches_near = eye_vertices[:, 2].max() > _near_limit(camera)
    return None if reaches_near else turned_away_faces(mesh, model_view, camera, arrays)


def turned_away_faces(mesh, model_view: np.ndarray, camera, arrays=None) -> np.ndarray | None:
    """(F,) bool: the faces of a mesh that bounds a solid (Mesh.outward_planes)
    which turn away from the viewer by more than rounding can explain, or
    None for a mesh that bounds none; hidden_back_faces' test without its
    near-plane condition.  It reads the mesh and the model-view matrix only,
    not the eye-space vertices, so eye_space_geometry runs it beside the
    vertex passes.  arrays: an ArrayPool for the result, or None."""
    planes = mesh.outward_planes
    if planes is None:
        return None
    normal, offset, size = planes
    # The viewpoint in model space (normals transform by the inverse
    # transpose, so n_eye . v_eye = n . v_model): the eye for a perspective
    # camera, a point at infinity along the view direction for an orthographic one.
    to_model = np.linalg.inv(model_view)
    perspective = camera.projection == "perspective"
    if perspective:
        point = to_model[:3, 3]                                        # the eye-space origin
        scale = 1.0 + np.linalg.norm(point)
    else:
        point = to_model[:3, :3] @ np.array([0.0, 0.0, -1.0])          # rays along -z in eye space
        scale = np.linalg.norm(point)
    compiled = rows_compiled.for_rows(normal.shape[0])
    if compiled is not None:
        out = np.empty(normal.shape[0], bool) if arrays is None else arrays.empty(normal.shape[0], bool)
        c64 = np.ascontiguousarray          # the compiled signature: C-contiguous float64 (no copy when so)
        compiled.turned_away(c64(normal, np.float64), c64(offset, np.float64), c64(size, np.float64),
                             c64(point, np.float64), float(scale), perspective, out)
        return out
    towards_view = offset - _dot3(normal, point) if perspective else _dot3(normal, point)
    # turned away from the viewer by more than rounding can explain
    return towards_view > 1e-9 * (size * scale)


#: Vertices from which eye_space_geometry runs the second half of the normals' pass beside
#: the positions' (on _beside, after the hidden-face test): 518k-triangle sphere (259k
#: vertices), AMD EPYC, 2 cores: see docs/design.md
SPLIT_NORMALS_ROWS = 32768

_BESIDE_LOCK = threading.Lock()
_BESIDE: dict = {}


def _splits(n: int) -> bool:
    """Whether a pass over n rows is split with the thread beside (_in_pair)."""
    return n >= SPLIT_NORMALS_ROWS and rows_compiled.for_rows(n) is not None


def _in_pair(first, second, beside: bool) -> tuple:
    """(first(), second()), second on _beside while first runs here where beside
    (both compiled passes release the GIL).  Either way both have finished when
    this returns or raises: the arrays they write cannot go back to the pool
    while one is still writing them."""
    if not beside:
        return first(), second()
    made = _beside().submit(second)
    try:
        a = first()
    finally:
        b = made.result()
    return a, b


def _beside():
    """A one-thread executor of this process for work that runs beside the
    vertex passes (turned_away_faces): the compiled passes release the GIL,
    and two streams of memory on two cores go faster than one after the
    other (1080p frame, 518k-triangle sphere: 6.4 -> 4.5 ms for the two).
    A new one after a fork (the child has none of the parent's threads)."""
    with _BESIDE_LOCK:
        pid, pool = _BESIDE.get("pool", (None, None))
        if pid != os.getpid():
            pool = ThreadPoolExecutor(1, thread_name_prefix="clshade-geometry")
            _BESIDE["pool"] = (os.getpid(), pool)
        return pool


@functools.lru_cache(maxsize=64)
def _object_ids(n: int, index: int) -> np.ndarray:
    """(n,) int32 filled with index, read-only: the per-face and per-vertex
    object ids of a one-object scene are the same every frame, so they are
    made once (a fresh array's first touch costs page faults every frame)."""
    ids = np.full(n, index, dtype=np.int32)
    ids.setflags(write=False)
    return ids


def _joined(column, arrays) -> np.ndarray:
    """The objects' arrays of one kind, end to end: in an array of the pool
    (page-aligned: a zero-copy device wraps it as it is, where Intel's CPU
    runtime copies a misaligned one on every upload; kept for later frames),
    or a new one where there is no pool."""
    if arrays is None:
        return np.concatenate(column)
    out = arrays.empty((sum(c.shape[0] for c in column),) + column[0].shape[1:], np.result_type(*column))
    return np.concatenate(column, out=out)


def eye_space_geometry(scene, cull_hidden: bool = True, arrays=None, vertex_records: bool = False) -> SceneGeometry:
    """Transform every object of scene into eye space (positions by model-view,
    normals by its inverse-transpose) and concatenate them.  cull_hidden:
    mark the back faces that cannot be seen (hidden_back_faces).  arrays:
    an ArrayPool (clshade.arrays) the per-vertex arrays come from, so that a
    frame reuses the memory of a finished one, or None (new arrays).
    vertex_records: also make SceneGeometry.vertex_records (one-object
    scenes; in the same passes, where rounding the rows later would read them
    again after the raster has pushed them out of the cache)."""
    view = scene.camera.view
    parts, sources, centroid_sources, hidden = [], [], [], []
    offset = 0

    def rows(n, width=3, dtype=np.float64):
        # (n, width) per-vertex rows: from the pool for a one-object scene (whose arrays are the
        # geometry's own), new otherwise (they are concatenated below)
        shape = (n, width)
        return np.empty(shape, dtype) if arrays is None or len(scene.objects) > 1 else arrays.empty(shape, dtype)

    rounded = vertex_records and len(scene.objects) == 1
    records = None

    for index, obj in enumerate(scene.objects):
        mv = view @ obj.model
        nm = transforms.normal_matrix(mv)
        n = obj.mesh.n_vertices
        if rounded:
            records = rows(n, rows_compiled.RECORD_WIDTH, np.float32)
        # the hidden-face test reads the mesh and mv only: beside the vertex passes, for large meshes
        beside = cull_hidden and obj.mesh.outward_planes is not None and \
            rows_compiled.for_rows(obj.mesh.n_faces) is not None
        turned_away = _beside().submit(turned_away_faces, obj.mesh, mv, scene.camera, arrays) if beside else None
        # the normals' pass in two halves for large meshes, the second beside the positions'
        # pass and the first half (the rows are independent)
        eye_normals = rows(n)
        split = n - n // 2 if _splits(n) else n

        def normal_rows(lo, hi):
            normals.transform_unit_rows(nm, obj.mesh.vertex_normals[lo:hi], out=eye_normals[lo:hi],
                                        records=None if records is None else records[lo:hi])

        def positions_and_first_normals():
            out = _eye_positions(mv, obj.mesh.vertices, rows(n), records, _near_limit(scene.camera),
                                 f"objects[{index}] (eye-space vertices)")
            normal_rows(0, split)
            return out
        (verts, reaches_near), _ = _in_pair(positions_and_first_normals,
                                            lambda: normal_rows(split, n) if split < n else None, split < n)
        parts.append((
            verts,
            eye_normals,
            obj.mesh.faces + offset if offset else obj.mesh.faces,
            _object_ids(obj.mesh.n_faces, index),
            _object_ids(n, index),
        ))
        sources.append((obj.mesh.face_normals, nm))
        centroid_sources.append((obj.mesh.face_centroids, mv))
        if turned_away is not None:
            faces_away = turned_away.result()
            hidden.append(None if reaches_near else faces_away)
        else:
            hidden.append(hidden_back_faces(obj.mesh, verts, mv, scene.camera, arrays, reaches_near)
                          if cull_hidden else None)
        offset += obj.mesh.n_vertices
    # one object (the common case): its arrays as they are, no copies
    cat = [column[0] if len(column) == 1 else _joined(column, arrays) for column in zip(*parts)]
    hidden_faces = None
    if any(h is not None for h in hidden):
        hidden_faces = np.concatenate([h if h is not None else np.zeros(o.mesh.n_faces, bool)
                                       for h, o in zip(hidden, scene.objects)])
    return SceneGeometry(
        vertices=cat[0], vertex_normals=cat[1], faces=cat[2].astype(np.int32, copy=False),
        face_material=cat[3], vertex_material=cat[4],
        materials=tuple(o.material for o in scene.objects), face_normal_sources=tuple(sources),
        face_centroid_sources=tuple(centroid_sources), hidden_faces=hidden_faces, vertex_records=records,
        arrays=arrays)
