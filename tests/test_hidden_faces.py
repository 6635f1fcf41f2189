"""Closed meshes and the back faces the rasterizer may skip.

The claim checked here: skipping the back faces of a closed mesh that lies
beyond the near plane never changes the G-buffer (the same winners, bit for
bit), for perspective and orthographic cameras and for mirroring models."""
import numpy as np
import pytest

import clshade
from clshade import shapes, topology
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize
from clshade.transforms import scaling, translation

from conftest import simple_scene


def _sign(vertices, faces):
    """The one orientation of a single-piece mesh (+1 / -1), or None."""
    signs = topology.outward_signs(vertices, faces)
    if signs is None:
        return None
    assert np.all(signs == signs[0])
    return int(signs[0])


def test_outward_signs_of_known_meshes():
    sphere = shapes.sphere(1.0, 24, 12)
    assert _sign(sphere.vertices, sphere.faces) == 1
    assert _sign(sphere.vertices, sphere.faces[:, ::-1]) == -1
    assert _sign(shapes.torus().vertices, shapes.torus().faces) in (1, -1)
    # open surfaces: a plane, and a cube whose faces do not share vertices
    assert shapes.plane(2.0, 3).outward_signs is None
    import pyvista as pv
    assert clshade.Mesh.from_pyvista(pv.Cube(clean=False)).outward_signs is None
    # the built-in cube is split at its creases, which keeps it closed (by position)
    assert np.all(shapes.cube().outward_signs == 1)


def test_outward_signs_reject_holes_flips_and_repeated_vertices():
    sphere = shapes.sphere(1.0, 24, 12)
    v, f = sphere.vertices, sphere.faces.copy()
    assert topology.outward_signs(v, f[1:]) is None                   # a hole
    flipped = f.copy()
    flipped[5] = flipped[5, ::-1]                                      # one face against the others
    assert topology.outward_signs(v, flipped) is None
    repeated = f.copy()
    repeated[7, 1] = repeated[7, 0]
    assert topology.outward_signs(v, repeated) is None


def _two_spheres(second_inside_out: bool) -> clshade.Mesh:
    """Two separate spheres in one mesh; the second may be modelled inside out."""
    a, b = shapes.sphere(0.6, 24, 12), shapes.sphere(0.5, 20, 10)
    fb = b.faces[:, ::-1] if second_inside_out else b.faces
    return clshade.Mesh(np.concatenate([a.vertices - (0.7, 0, 0), b.vertices + (0.7, 0, 0)]),
                        np.concatenate([a.faces, fb + a.n_vertices]))


def test_each_piece_of_a_mesh_is_oriented_on_its_own():
    mesh = _two_spheres(second_inside_out=True)
    signs = mesh.outward_signs
    n_a = shapes.sphere(0.6, 24, 12).n_faces
    assert np.all(signs[:n_a] == 1) and np.all(signs[n_a:] == -1)
    assert np.all(_two_spheres(second_inside_out=False).outward_signs == 1)


def _both(scene, w, h):
    proj = scene.camera.projection_matrix(w / h)
    culled = eye_space_geometry(scene)
    full = eye_space_geometry(scene, cull_hidden=False)
    return culled, rasterize(culled, proj, w, h), rasterize(full, proj, w, h)


@pytest.mark.parametrize("model", [None, scaling((-1.0, 1.0, 1.0)), scaling((1.0, 0.4, 2.0)) @ translation((0.2, 0, 0))],
                         ids=["identity", "mirrored", "non-uniform"])
@pytest.mark.parametrize("mesh", ["sphere", "torus", "two spheres, one inside out"])
@pytest.mark.parametrize("camera", [
    clshade.Camera.look_at((0.3, 0.5, 3.0), (0, 0, 0), (0, 1, 0), fov_y=50),
    clshade.Camera.orthographic((0.3, 2.0, 3.0), (0, 0, 0), (0, 1, 0), height=3.0, near=0.5)],
    ids=["perspective", "orthographic"])
def test_skipping_hidden_back_faces_leaves_the_gbuffer_unchanged(mesh, model, camera):
    m = {"sphere": lambda: shapes.sphere(1.0, 40, 20), "torus": lambda: shapes.torus(u=48, v=24),
         "two spheres, one inside out": lambda: _two_spheres(second_inside_out=True)}[mesh]()
    scene = simple_scene(mesh=m, camera=camera, model=model)
    geom, culled, full = _both(scene, 120, 90)
    assert geom.hidden_faces is not None and 0.3 < geom.hidden_faces.mean() < 0.8
    # nothing the culled faces drew survives the depth test
    assert not np.any(geom.hidden_faces[full.face_id[full.covered]])
    for field in ("face_id", "material_id", "depth", "position_planes", "normal_planes", "bary_planes"):
        assert np.array_equal(getattr(culled, field), getattr(full, field)), field


def test_no_faces_skipped_when_the_near_plane_cuts_the_mesh_or_the_camera_is_inside():
    inside = simple_scene(camera=clshade.Camera.look_at((0, 0, 0.2), (0, 0, -1), (0, 1, 0), near=0.05))
    assert eye_space_geometry(inside).hidden_faces is None
    cut = simple_scene(camera=clshade.Camera.look_at((0, 0, 1.5), (0, 0, 0), (0, 1, 0), near=0.8))
    assert eye_space_geometry(cut).hidden_faces is None
    # an open mesh next to a closed one: only the closed one's faces may be skipped
    scene = clshade.Scene([clshade.Object(shapes.sphere(1.0, 16, 8)),
                           clshade.Object(shapes.plane(3.0, 2), model=translation((0, -1.5, 0)))],
                          [clshade.PointLight((2, 3, 4))], clshade.Camera.look_at((0, 1, 5), (0, 0, 0), (0, 1, 0)))
    hidden = eye_space_geometry(scene).hidden_faces
    n_sphere = scene.objects[0].mesh.n_faces
    assert hidden[:n_sphere].any() and not hidden[n_sphere:].any()


def test_outward_signs_reject_an_edge_of_four_faces():
    # two tetrahedra glued along one edge only: every edge has its reverse,
    # but edge (0, 1) belongs to four faces (not a manifold surface)
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, -1]], float)
    tet_a = [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]]
    tet_b = [[0, 1, 4], [0, 5, 1], [1, 5, 4], [0, 4, 5]]
    assert topology.outward_signs(v, np.array(tet_a)) is not None
    assert topology.outward_signs(v, np.array(tet_b)) is not None
    assert topology.outward_signs(v, np.array(tet_a + tet_b)) is None


def test_renderer_can_draw_every_face(monkeypatch):
    # skip_hidden_faces=False reaches the geometry (no face marked hidden),
    # and a closed sphere seen from outside gives the same image either way.
    import clshade.render as render_module
    seen = []
    original = render_module.eye_space_geometry

    def spy(scene, cull_hidden=True, **kwargs):
        geom = original(scene, cull_hidden, **kwargs)
        seen.append(geom.hidden_faces is not None)
        return geom
    monkeypatch.setattr(render_module, "eye_space_geometry", spy)
    scene = simple_scene()
    skipping = clshade.Renderer().render(scene, 40, 30)
    drawing = clshade.Renderer(skip_hidden_faces=False).render(scene, 40, 30)
    assert seen == [True, False]
    assert np.array_equal(skipping.gbuffer.face_id, drawing.gbuffer.face_id)
    assert np.array_equal(skipping.color, drawing.color)


@pytest.mark.parametrize("eye", [(0.4, 0.3, 3.0), (0.0, 0.0, 1.05)])
def test_hidden_faces_found_beside_the_vertex_passes_are_hidden_back_faces(eye):
    """A mesh large enough for the compiled passes: eye_space_geometry runs
    the turned-away test on another thread while it transforms the
    vertices; its result is hidden_back_faces' (the same flags, and None
    where the near plane cuts the mesh: a camera 0.05 from a sphere of
    radius 1, nearer than its near plane)."""
    from clshade import geometry, rows_compiled
    mesh = shapes.sphere(1.0, 192, 96)
    assert rows_compiled.kernels() is not None           # compiled now: for_rows does not wait
    assert rows_compiled.for_rows(mesh.n_faces) is not None
    for near in (0.1, 0.2):
        camera = clshade.Camera.look_at(eye, (0, 0, 0), (0, 1, 0), near=near)
        scene = clshade.Scene([clshade.Object(mesh)], [clshade.PointLight((1, 2, 3))], camera)
        got = eye_space_geometry(scene)
        mv = camera.view @ scene.objects[0].model
        want = geometry.hidden_back_faces(mesh, got.vertices, mv, camera)
        assert (want is None) == (eye[2] < 2)
        if want is None:
            assert got.hidden_faces is None
        else:
            assert got.hidden_faces is not None and np.array_equal(got.hidden_faces, want) and want.any()
