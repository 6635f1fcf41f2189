"""Meshes from and to pyvista and mesh files: triangulation, polygon normals, formats, errors."""
from __future__ import annotations

import numpy as np
import pytest
import pyvista as pv

import clshade
from clshade import meshio


def _quad_mesh():
    """Two quads sharing an edge (a bent strip): 6 points, 2 polygons."""
    pts = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 1], [2, 1, 1]], float)
    faces = np.array([4, 0, 1, 2, 3, 4, 1, 4, 5, 2])
    return pv.PolyData(pts, faces)


def test_quads_triangulate_and_keep_their_polygon_normal():
    mesh = clshade.Mesh.from_pyvista(_quad_mesh())
    assert mesh.faces.shape == (4, 3) and mesh.faces.dtype == np.int32
    assert mesh.vertices.dtype == np.float64 and mesh.vertices.shape == (6, 3)
    n = mesh.face_normals
    # both triangles of each quad carry the quad's normal: one flat face per quad
    np.testing.assert_allclose(n[0], n[1])
    np.testing.assert_allclose(n[2], n[3])
    np.testing.assert_allclose(n[0], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(n[2], [-1 / np.sqrt(2), 0, 1 / np.sqrt(2)], atol=1e-12)


def test_non_planar_quad_gets_newell_normal_on_both_triangles():
    pts = np.array([[0, 0, 0], [1, 0, 0.2], [1, 1, 0], [0, 1, 0.2]], float)
    mesh = clshade.Mesh.from_pyvista(pv.PolyData(pts, np.array([4, 0, 1, 2, 3])))
    want = meshio.polygon_newell_normals(pts, np.array([0, 4]), np.array([0, 1, 2, 3]))[0]
    np.testing.assert_allclose(mesh.face_normals, [want, want], atol=1e-12)
    # the two triangles on their own would each tilt one way
    own = clshade.Mesh(mesh.vertices, mesh.faces).face_normals
    assert not np.allclose(own[0], own[1])


def test_concave_polygon_and_strips():
    # an L-shaped hexagon in z = 0: concave, every triangle keeps +z
    pts = np.array([[0, 0, 0], [2, 0, 0], [2, 1, 0], [1, 1, 0], [1, 2, 0], [0, 2, 0]], float)
    mesh = clshade.Mesh.from_pyvista(pv.PolyData(pts, np.array([6, 0, 1, 2, 3, 4, 5])))
    assert mesh.n_faces == 4
    np.testing.assert_allclose(mesh.face_normals, np.tile([0, 0, 1.0], (4, 1)), atol=1e-12)
    strip = pv.PolyData(np.array([[0, 0, 0], [0, 1, 0], [1, 0, 0], [1, 1, 0]], float), strips=np.array([4, 0, 1, 2, 3]))
    assert clshade.Mesh.from_pyvista(strip).n_faces == 2


def test_keep_normals_and_round_trip_through_pyvista():
    data = pv.Sphere(theta_resolution=12, phi_resolution=8).compute_normals()
    mesh = clshade.Mesh.from_pyvista(data, keep_normals=True)
    np.testing.assert_allclose(mesh.vertex_normals, data.point_data["Normals"], atol=1e-6)
    averaged = clshade.Mesh.from_pyvista(data)
    assert not np.allclose(averaged.vertex_normals, mesh.vertex_normals, atol=1e-9)
    pd = mesh.to_pyvista()
    assert isinstance(pd, pv.PolyData) and pd.n_cells == mesh.n_faces
    back = clshade.Mesh.from_pyvista(pd, keep_normals=True)
    np.testing.assert_array_equal(back.vertices, mesh.vertices)
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_allclose(back.vertex_normals, mesh.vertex_normals, atol=1e-12)
    np.testing.assert_allclose(back.face_normals, mesh.face_normals, atol=1e-12)
    with pytest.raises(clshade.ValidationError, match="keep_normals"):
        clshade.Mesh.from_pyvista(_quad_mesh(), keep_normals=True)


def test_other_datasets_and_bad_input():
    grid = pv.ImageData(dimensions=(3, 3, 3)).cast_to_unstructured_grid()
    mesh = clshade.Mesh.from_pyvista(grid)           # the outer surface: 6 sides of 4 quads
    assert mesh.n_faces == 48
    with pytest.raises(clshade.ValidationError, match="polydata"):
        clshade.Mesh.from_pyvista(np.zeros((3, 3)))
    with pytest.raises(clshade.ValidationError, match="no polygons"):
        clshade.Mesh.from_pyvista(pv.PolyData(np.random.default_rng(0).random((5, 3))))


@pytest.mark.parametrize("ext", ["ply", "obj", "stl", "vtk", "vtp"])
def test_read_each_format(tmp_path, ext):
    data = pv.Cube(clean=False)                      # 6 quads, 24 points
    path = tmp_path / f"cube.{ext}"
    data.save(str(path)) if ext != "obj" else _write_obj(path)
    mesh = clshade.Mesh.read(path)
    assert mesh.n_faces == 12
    if ext != "stl":                                 # STL stores triangles only: no quads to keep
        normals = np.round(mesh.face_normals, 12)
        assert len({tuple(r) for r in normals}) == 6  # each quad one flat face
    np.testing.assert_allclose(np.abs(mesh.vertices).max(axis=0), [0.5, 0.5, 0.5], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(mesh.face_normals, axis=1), 1.0, atol=1e-12)


def _write_obj(path):
    v = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
    quads = [(1, 4, 3, 2), (5, 6, 7, 8), (1, 2, 6, 5), (2, 3, 7, 6), (3, 4, 8, 7), (4, 1, 5, 8)]
    text = "".join(f"v {x - 0.5} {y - 0.5} {z - 0.5}\n" for x, y, z in v)
    text += "".join("f " + " ".join(map(str, q)) + "\n" for q in quads)
    path.write_text(text)


def test_read_keeps_file_normals(tmp_path):
    data = pv.Sphere(theta_resolution=10, phi_resolution=6).compute_normals(cell_normals=False)
    path = tmp_path / "s.ply"
    data.save(str(path))
    mesh = clshade.Mesh.read(path, keep_normals=True)
    np.testing.assert_allclose(mesh.vertex_normals, data.point_data["Normals"], atol=1e-6)


def test_read_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no such mesh file"):
        clshade.Mesh.read(tmp_path / "missing.ply")
    with pytest.raises(clshade.ValidationError, match="directory"):
        clshade.Mesh.read(tmp_path)
    for name in ("junk.ply", "junk.stl", "junk.obj"):
        (tmp_path / name).write_text("this is not a mesh\n")
        with pytest.raises(clshade.ValidationError, match="path: .*no usable mesh"):
            clshade.Mesh.read(tmp_path / name)
    (tmp_path / "notes.txt").write_text("hello\n")
    with pytest.raises(clshade.ValidationError, match="cannot read"):
        clshade.Mesh.read(tmp_path / "notes.txt")
    with pytest.raises(clshade.ValidationError, match="path"):
        clshade.Mesh.read(42)
