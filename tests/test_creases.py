"""Crease-angle normals (clshade.creases, Mesh.with_creases): flat faces stay
flat, curved ones smooth, VTK's compute_normals agrees, and split closed
meshes keep their hidden back faces skipped."""
import numpy as np
import pytest
import pyvista as pv
from pyvista import examples

import clshade
from clshade import Mesh, shapes, scenefile
from clshade.errors import ValidationError
from clshade.raster import rasterize
from clshade.geometry import eye_space_geometry


def dihedral_angles(mesh):
    """Degrees between the normals of every pair of faces that share an edge (by position)."""
    _, weld = np.unique(mesh.vertices, axis=0, return_inverse=True)
    f = weld.reshape(-1)[mesh.faces]
    a, b = f.reshape(-1), np.roll(f, -1, axis=1).reshape(-1)
    key = np.minimum(a, b) * f.max() + np.maximum(a, b)
    face = np.repeat(np.arange(mesh.n_faces), 3)
    order = np.argsort(key)
    same = key[order][1:] == key[order][:-1]
    n = mesh.face_normals
    dots = np.einsum("ij,ij->i", n[face[order][:-1][same]], n[face[order][1:][same]])
    return np.degrees(np.arccos(np.clip(dots, -1, 1)))


def test_a_cube_s_faces_are_exactly_flat():
    mesh = Mesh.from_pyvista(pv.Cube(), crease_angle=30)      # 8 shared corners in
    assert mesh.n_vertices == 24 and mesh.n_faces == 12
    corner_normals = mesh.vertex_normals[mesh.faces]          # (12, 3, 3)
    np.testing.assert_array_equal(corner_normals, np.repeat(mesh.face_normals[:, None], 3, axis=1))
    assert set(np.abs(mesh.vertex_normals).sum(axis=1)) == {1.0}   # axis-aligned unit vectors


def test_the_built_in_cube_is_split_and_still_closed():
    mesh = shapes.cube()
    np.testing.assert_array_equal(mesh.vertex_normals[mesh.faces],
                                  np.repeat(mesh.face_normals[:, None], 3, axis=1))
    assert mesh.outward_signs is not None and np.all(mesh.outward_signs == 1)


def test_no_split_leaves_a_mesh_unchanged_and_everything_smooth_above_the_largest_angle():
    sphere = Mesh.from_pyvista(pv.Sphere(theta_resolution=24, phi_resolution=12))
    largest = dihedral_angles(sphere).max()
    assert 10 < largest < 40
    for angle in (largest + 0.01, 60, 180):
        split = sphere.with_creases(angle)
        np.testing.assert_array_equal(split.vertices, sphere.vertices)
        np.testing.assert_array_equal(split.faces, sphere.faces)
        np.testing.assert_allclose(split.vertex_normals, sphere.vertex_normals, atol=1e-15)
    # and below it, the sharpest edges split
    assert sphere.with_creases(largest - 0.01).n_vertices > sphere.n_vertices


def test_a_cylinder_keeps_its_caps_sharp_and_its_side_smooth():
    res = 32
    mesh = Mesh.from_pyvista(pv.Cylinder(resolution=res, capping=True), crease_angle=30)
    n = mesh.vertex_normals
    axis = np.array([1.0, 0, 0])       # pyvista's default direction
    cap = np.abs(mesh.face_normals @ axis) > 0.5
    cap_corners = n[mesh.faces[cap]].reshape(-1, 3)
    np.testing.assert_allclose(np.abs(cap_corners @ axis), 1.0, atol=1e-12)     # caps: flat
    side = n[mesh.faces[~cap]].reshape(-1, 3)
    np.testing.assert_allclose(side @ axis, 0.0, atol=1e-12)                    # side: radial...
    p = mesh.vertices[mesh.faces[~cap]].reshape(-1, 3)
    radial = p - np.outer(p @ axis, axis)
    radial /= np.linalg.norm(radial, axis=1)[:, None]
    # ...and smooth: nearer the radial direction than either neighbouring
    # facet's normal (which is off by half a facet, 180/res degrees).  Not
    # exactly radial: each face counts once, and a vertex touches one or two
    # triangles of each neighbouring quad (VTK weighs them the same way)
    cos = np.einsum("ij,ij->i", side, radial)
    off = np.degrees(np.arccos(np.clip(cos, -1, 1)))
    assert off.max() < 180 / res - 1
    facet = np.repeat(mesh.face_normals[~cap], 3, axis=0)
    assert np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", side, facet), -1, 1))).min() > 1
    # the cap and side vertices on each rim are separate; the mesh is closed by position
    assert mesh.n_vertices == 4 * res
    assert mesh.outward_signs is not None


@pytest.mark.parametrize("loader", [examples.load_nut, examples.load_ant, examples.load_airplane])
@pytest.mark.parametrize("angle", [30, 60])
def test_normals_agree_with_vtk_compute_normals(loader, angle):
    base = Mesh.from_pyvista(loader())
    triangles = base.to_pyvista(normals=False)       # the same triangles for both
    ours = base.with_creases(angle)
    vtk = triangles.compute_normals(feature_angle=angle, split_vertices=True, consistent_normals=False,
                                    auto_orient_normals=False, cell_normals=False)
    assert vtk.n_points == ours.n_vertices
    vtk_faces = np.asarray(vtk.faces).reshape(-1, 4)[:, 1:]
    theirs = np.asarray(vtk.point_data["Normals"], dtype=np.float64)[vtk_faces]
    mine = ours.vertex_normals[ours.faces]
    cos = np.clip(np.sum(mine * theirs, axis=-1) / np.linalg.norm(theirs, axis=-1), -1, 1)
    assert np.degrees(np.arccos(cos)).max() < 1e-4       # VTK's normals are float32
    np.testing.assert_array_equal(ours.vertices[ours.faces], base.vertices[base.faces])   # same corners


def test_the_nut_is_split_by_default_and_flat_where_it_is_flat():
    nut = shapes.bundled("nut")
    smooth = shapes.bundled("nut", crease_angle=None)
    assert nut.n_vertices > smooth.n_vertices and nut.n_faces == smooth.n_faces
    np.testing.assert_array_equal(nut.faces.shape, smooth.faces.shape)
    # a face whose neighbours all lie in its plane has its own normal at every corner
    corner = nut.vertex_normals[nut.faces]
    dev = np.degrees(np.arccos(np.clip(np.einsum("ijk,ik->ij", corner, nut.face_normals), -1, 1)))
    assert np.median(dev) < 1e-6 < np.median(np.degrees(np.arccos(np.clip(np.einsum(
        "ijk,ik->ij", smooth.vertex_normals[smooth.faces], smooth.face_normals), -1, 1))))
    assert nut.outward_signs is not None


def test_hidden_faces_of_a_split_closed_mesh_are_skipped_and_change_nothing():
    mesh = shapes.bundled("nut")
    scene = clshade.Scene([clshade.Object(mesh)], [clshade.PointLight((2, 3, 4))],
                          clshade.Camera.look_at((1.5, 2, 3), (0, 0, 0), (0, 1, 0)))
    culled = eye_space_geometry(scene, cull_hidden=True)
    assert culled.hidden_faces is not None and 0.3 < culled.hidden_faces.mean() < 0.7
    full = eye_space_geometry(scene, cull_hidden=False)
    proj = scene.camera.projection_matrix(96 / 72)
    a = rasterize(culled, proj, 96, 72, backend="numpy")
    b = rasterize(full, proj, 96, 72, backend="numpy")
    np.testing.assert_array_equal(a.face_id, b.face_id)
    np.testing.assert_array_equal(a.depth, b.depth)


def test_bad_crease_angles_are_named():
    with pytest.raises(ValidationError, match="angle: expected a value <= 180"):
        shapes.sphere().with_creases(200)
    with pytest.raises(ValidationError, match="crease_angle: expected a real number"):
        Mesh.from_pyvista(pv.Cube(), crease_angle="sharp")
    with pytest.raises(ValidationError, match="crease_angle: .*keep_normals"):
        Mesh.from_pyvista(pv.Cube().compute_normals(), crease_angle=30, keep_normals=True)


def test_scene_files_take_a_crease_angle_per_object(tmp_path):
    text = """
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]
[[objects]]
mesh = "sphere"
args = { theta = 12, phi = 6 }
crease_angle = 20
[[objects]]
mesh = "sphere"
args = { theta = 12, phi = 6 }
"""
    sf = scenefile.loads(text)
    split, plain = (o.mesh for o in sf.scene.objects)
    assert split.n_vertices > plain.n_vertices
    assert sf.meshes[0].crease_angle == 20.0
    again = scenefile.loads(scenefile.dumps(sf))
    assert again.scene.objects[0].mesh.n_vertices == split.n_vertices
    with pytest.raises(ValidationError, match=r"objects\[0\]\.crease_angle: expected degrees in \[0, 180\]"):
        scenefile.loads(text.replace("crease_angle = 20", "crease_angle = -5"))
