"""Eye-space geometry: what flat shading lights (face centroids and normals)
and the unit-length helper every normal goes through."""
import numpy as np
import pytest

import clshade
from clshade import shapes, transforms
from clshade.geometry import eye_space_geometry
from clshade.normals import unit_rows

from conftest import simple_scene


def test_unit_rows_scales_rows_to_length_one_and_zeroes_only_zero_rows():
    rng = np.random.default_rng(7)
    v = rng.normal(size=(1000, 3)) * 10.0 ** rng.uniform(-300, 300, size=(1000, 1))
    v[::97] = 0.0
    v[5] = (1e-310, 0.0, 0.0)                        # a denormal still has a direction
    v[6] = (0.0, -5e-324, 5e-324)
    u = unit_rows(v)
    zero = ~np.any(v != 0, axis=1)
    np.testing.assert_allclose(np.linalg.norm(u[~zero], axis=1), 1.0, rtol=1e-15)
    np.testing.assert_array_equal(u[5], (1.0, 0.0, 0.0))
    np.testing.assert_allclose(u[6], (0.0, -2 ** -0.5, 2 ** -0.5), rtol=1e-15)
    scaled = v / np.max(np.abs(v), axis=1, initial=1e-320)[:, None]
    np.testing.assert_allclose(u[~zero], scaled[~zero] / np.linalg.norm(scaled[~zero], axis=1)[:, None],
                               rtol=1e-15, atol=0)
    with np.errstate(over="ignore", under="ignore"):
        length = np.linalg.norm(v, axis=1)
    plain = (length > 1e-150) & (length < 1e150)     # these: the plain division, bit for bit
    np.testing.assert_array_equal(u[plain], v[plain] / length[plain, None])
    assert np.all(u[zero] == 0) and not np.any(np.signbit(u[zero]))


def test_face_centroids_and_normals_are_those_of_the_eye_space_triangles():
    # a non-uniformly scaled, rotated and moved torus beside a second object:
    # centroids are the mean of the eye-space corners, normals perpendicular
    # to the eye-space triangles and facing as the model's do
    model = (transforms.translation((0.5, -0.2, 0.3)) @ transforms.rotation(40, (1, 2, 3))
             @ transforms.scaling((1.0, 0.4, 2.5)))
    scene = simple_scene(mesh=shapes.torus())
    scene = clshade.Scene([clshade.Object(shapes.torus(), model=model),
                           clshade.Object(shapes.sphere(0.5, 12, 6), model=transforms.translation((2, 0, 0)))],
                          scene.lights, scene.camera)
    geom = eye_space_geometry(scene)
    corners = geom.vertices[geom.faces]                          # (F, 3, 3) eye space
    scale = np.abs(geom.vertices).max()
    np.testing.assert_allclose(geom.face_centroids, corners.mean(axis=1), rtol=0, atol=1e-14 * scale)
    cross = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    big = np.linalg.norm(cross, axis=1) > 1e-12
    cross = cross[big] / np.linalg.norm(cross[big], axis=1, keepdims=True)
    cos = np.sum(cross * geom.face_normals[big], axis=1)
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_transforms_are_a_fixed_order_of_rounded_operations():
    # ((x m0 + y m1) + z m2) + m3 per component, whatever the number of rows
    # (chunks): the same on every machine, unlike a BLAS product
    rng = np.random.default_rng(7)
    m = rng.normal(size=(4, 4))
    for n in (0, 1, 5, 8192, 8193, 20000):
        p = rng.normal(size=(n, 3)) * 10.0 ** rng.integers(-5, 5, size=(n, 1))
        x, y, z = p[:, 0:1], p[:, 1:2], p[:, 2:3]
        want = ((x * m[:, 0] + y * m[:, 1]) + z * m[:, 2]) + m[:, 3]
        got = transforms.apply_rows(m, p, 4, affine=True)
        assert got.shape == (n, 4) and np.array_equal(got.view(np.uint64), want.view(np.uint64))
        assert np.array_equal(transforms.transform_points(m, p), want[:, :3])
        assert np.array_equal(transforms.apply_linear(m[:3, :3], p), ((x * m[:3, 0] + y * m[:3, 1]) + z * m[:3, 2]))
    big = rng.normal(size=(20000, 3))
    assert np.array_equal(unit_rows(big)[8000:8400], unit_rows(big[8000:8400]))


@pytest.mark.parametrize("compiled", [True, False])
def test_vertex_records_are_the_eye_space_rows_rounded_with_zero_padding(monkeypatch, compiled):
    """SceneGeometry.vertex_records, made in the eye-space passes (compiled)
    or after them (numpy fallback): positions in columns 0..2 and normals in
    3..5 rounded to float32, zeros in the last two."""
    from clshade import rows_compiled
    if compiled:
        monkeypatch.setattr(rows_compiled, "MIN_ROWS", 0)
    else:
        monkeypatch.setitem(rows_compiled._STATE, "kernels", None)
    scene = clshade.Scene([clshade.Object(clshade.shapes.sphere(1.0, 24, 12))], [clshade.PointLight((1, 2, 3))],
                          clshade.Camera.look_at((0.3, 0.2, 3), (0, 0, 0), (0, 1, 0)))
    geometry = eye_space_geometry(scene, vertex_records=True)
    records = geometry.vertex_records
    assert records.shape == (geometry.vertices.shape[0], rows_compiled.RECORD_WIDTH) and records.dtype == np.float32
    assert np.array_equal(records[:, 0:3], geometry.vertices.astype(np.float32))
    assert np.array_equal(records[:, 3:6], geometry.vertex_normals.astype(np.float32))
    assert not records[:, 6:].any()
    assert eye_space_geometry(scene).vertex_records is None


@pytest.mark.parametrize("split", [True, False])
def test_normals_made_in_two_halves_are_the_numpy_rows(monkeypatch, split):
    """Large meshes get the second half of their normals' pass beside the
    positions' (geometry.SPLIT_NORMALS_ROWS): the eye-space normals and the
    records' normal columns are the numpy composition's bit for bit, both
    halves, and the positions and hidden faces are those of one pass."""
    from clshade import geometry, normals, rows_compiled
    if rows_compiled.kernels() is None:
        pytest.skip("numba unavailable")
    monkeypatch.setattr(rows_compiled, "MIN_ROWS", 0)
    monkeypatch.setattr(geometry, "SPLIT_NORMALS_ROWS", 1000 if split else 1 << 40)
    mesh = clshade.shapes.sphere(1.0, 96, 48)                          # 4.5k vertices
    scene = clshade.Scene([clshade.Object(mesh, model=transforms.translation((0.1, -0.2, 0.3)))],
                          [clshade.PointLight((1, 2, 3))],
                          clshade.Camera.look_at((0.3, 0.2, 3), (0, 0, 0), (0, 1, 0)))
    got = eye_space_geometry(scene, vertex_records=True)
    mv = scene.camera.view @ scene.objects[0].model
    want = normals.unit_rows_numpy(transforms.apply_rows_numpy(transforms.normal_matrix(mv), mesh.vertex_normals,
                                                                3, False))
    assert np.array_equal(got.vertex_normals.view(np.uint64), want.view(np.uint64))
    assert np.array_equal(got.vertex_records[:, 3:6], want.astype(np.float32))
    assert np.array_equal(got.vertices, transforms.apply_rows_numpy(mv, mesh.vertices, 3, True))
    monkeypatch.setattr(geometry, "SPLIT_NORMALS_ROWS", 1 << 40)
    one_pass = eye_space_geometry(scene, vertex_records=True)
    assert np.array_equal(got.hidden_faces, one_pass.hidden_faces) and got.hidden_faces.any()


@pytest.mark.parametrize("split", [True, False])
def test_face_rows_are_each_objects_rows_in_place_from_the_pool(monkeypatch, split):
    """Flat shading's per-face rows are, object after object in its place,
    the numpy transform of each mesh's centroids and the renormalised
    transform of its face normals, bit for bit, and face_planes (the normals
    beside the centroids for large meshes) their transposes in the kernel's
    dtype; with an ArrayPool they come from it, and a geometry still held
    keeps its rows when the next frame's are made."""
    from clshade import geometry, normals, rows_compiled
    from clshade.arrays import ArrayPool
    if rows_compiled.kernels() is None:
        pytest.skip("numba unavailable")
    monkeypatch.setattr(rows_compiled, "MIN_ROWS", 0)
    monkeypatch.setattr(geometry, "SPLIT_NORMALS_ROWS", 100 if split else 1 << 40)
    base = simple_scene()
    objects = [clshade.Object(shapes.torus(), model=transforms.rotation(30, (1, 1, 0)) @ transforms.scaling((1, 2, 3))),
               clshade.Object(shapes.sphere(0.5, 40, 20), model=transforms.translation((2, 0, 0)))]
    pool = ArrayPool()
    scenes = [clshade.Scene(objects[:1], base.lights, base.camera), clshade.Scene(objects, base.lights, base.camera)]
    for scene in scenes:
        geom = eye_space_geometry(scene, arrays=pool)
        planes = geom.face_planes(np.float32)
        centroids, face_normals = geom.face_centroids, geom.face_normals
        for plane, rows in zip(planes, (centroids, face_normals)):
            assert plane.dtype == np.float32 and plane.flags.c_contiguous
            assert np.array_equal(plane, rows.T.astype(np.float32))
        want_c, want_n = [], []
        for obj in scene.objects:
            mv = scene.camera.view @ obj.model
            want_c.append(transforms.apply_rows_numpy(mv, obj.mesh.face_centroids, 3, True))
            want_n.append(normals.unit_rows_numpy(transforms.apply_rows_numpy(
                transforms.normal_matrix(mv), obj.mesh.face_normals, 3, False)))
        assert np.array_equal(centroids.view(np.uint64), np.concatenate(want_c).view(np.uint64))
        assert np.array_equal(face_normals.view(np.uint64), np.concatenate(want_n).view(np.uint64))
        kept = (centroids.copy(), face_normals.copy())
        later = eye_space_geometry(scene, arrays=pool)
        later.face_planes(np.float64)
        assert later.face_centroids is not centroids and later.face_normals is not face_normals   # held: not reused
        assert np.array_equal(centroids, kept[0]) and np.array_equal(face_normals, kept[1])
        from clshade.arrays import ALIGNMENT
        assert centroids.ctypes.data % ALIGNMENT == 0 and face_normals.ctypes.data % ALIGNMENT == 0   # pool arrays
