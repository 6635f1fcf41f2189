"""The host rasterizer: coverage, fill rule, clipping, depth, barycentrics."""
import numpy as np
import pytest

import clshade
from clshade import shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize
from clshade.transforms import translation

from conftest import simple_scene


def gbuffer_of(scene, w, h, dtype=np.float64):
    return rasterize(eye_space_geometry(scene), scene.camera.projection_matrix(w / h), w, h, dtype=dtype)


def ortho_scene(vertices, faces, size=2.0):
    """Orthographic camera on the z = 0 plane: world x, y in [-size/2, size/2] fill the image."""
    cam = clshade.Camera.orthographic((0, 0, 5), (0, 0, 0), (0, 1, 0), height=size, near=1, far=10)
    return clshade.Scene([clshade.Object(clshade.Mesh(vertices, faces))], [clshade.PointLight((0, 0, 5))], cam)


def to_world(px, py, w, h, size=2.0):
    """World (x, y) of pixel coordinates in the orthographic scene above (square images)."""
    return px / w * size - size / 2, size / 2 - py / h * size


def test_square_covers_exactly_its_pixels():
    # A square from pixel 5 to pixel 15 on both axes of a 20 x 20 image: the
    # pixels whose centres (x + 0.5) lie inside are 5..14.
    x0, y0 = to_world(5, 15, 20, 20)
    x1, y1 = to_world(15, 5, 20, 20)
    verts = [[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0]]
    gb = gbuffer_of(ortho_scene(verts, [[0, 1, 2], [0, 2, 3]]), 20, 20)
    expected = np.zeros((20, 20), bool)
    expected[5:15, 5:15] = True
    np.testing.assert_array_equal(gb.covered, expected)


def test_triangle_coverage_matches_pixel_centre_test():
    # Independent check: a pixel is covered iff its centre is strictly inside
    # (vertices chosen off the pixel-centre lattice, so no centre is on an edge).
    w = h = 40
    tri_px = np.array([[3.3, 4.1], [35.7, 9.9], [12.2, 37.6]])
    verts = [[*to_world(x, y, w, h), 0.0] for x, y in tri_px]
    gb = gbuffer_of(ortho_scene(verts, [[0, 1, 2]]), w, h)
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    inside = np.ones((h, w), bool)
    for i in range(3):
        a, b = tri_px[i], tri_px[(i + 1) % 3]
        cross = (b[0] - a[0]) * (yy - a[1]) - (b[1] - a[1]) * (xx - a[0])
        inside &= cross > 0          # this winding is positive in y-down pixel space
    assert inside.sum() > 300
    np.testing.assert_array_equal(gb.covered, inside)


def fan_mesh(w, h, n=12, centre=(20.5, 20.5), radius=17.0):
    """Triangle fan whose vertices sit exactly on pixel centres, so shared edges
    pass through pixel centres and the fill rule decides them."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rim = np.stack([np.round(centre[0] + radius * np.cos(ang)) + 0.5,
                    np.round(centre[1] + radius * np.sin(ang)) + 0.5], axis=1)
    pts = np.vstack([centre, rim])
    verts = np.array([[*to_world(x, y, w, h), 0.0] for x, y in pts])
    faces = np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)])
    return verts, faces


def test_shared_edges_are_watertight_and_covered_once():
    w = h = 42
    verts, faces = fan_mesh(w, h)
    counts = np.zeros((h, w), int)
    for f in faces:                  # each triangle alone: their coverages must tile the fan
        counts += gbuffer_of(ortho_scene(verts, [f]), w, h).covered
    union = gbuffer_of(ortho_scene(verts, faces), w, h).covered
    assert counts.max() == 1, "a pixel on a shared edge was covered twice"
    np.testing.assert_array_equal(counts == 1, union)
    # no holes: every pixel centre strictly inside the rim polygon is covered
    centre = (21, 21)
    assert union[centre[1] - 10:centre[1] + 10, centre[0] - 10:centre[0] + 10].all()


def test_winding_does_not_matter():
    w = h = 32
    verts, faces = fan_mesh(w, h, n=7, centre=(15.5, 15.5), radius=12)
    a = gbuffer_of(ortho_scene(verts, faces), w, h)
    b = gbuffer_of(ortho_scene(verts, faces[:, ::-1]), w, h)
    np.testing.assert_array_equal(a.covered, b.covered)


def test_nearer_surface_wins_whatever_the_order():
    big = shapes.plane(4.0)
    near = clshade.Object(big, model=translation((0, 0, 1.0)) @ clshade.transforms.rotation(90, (1, 0, 0)))
    far = clshade.Object(big, model=translation((0, 0, -1.0)) @ clshade.transforms.rotation(90, (1, 0, 0)))
    cam = clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0))
    lights = [clshade.PointLight((0, 0, 5))]
    for order, near_index in (([near, far], 0), ([far, near], 1)):
        gb = gbuffer_of(clshade.Scene(order, lights, cam), 32, 32)
        assert gb.covered.all()
        assert np.all(gb.material_id == near_index)
        np.testing.assert_allclose(gb.position[..., 2], -4.0, atol=1e-9)


def test_equal_depth_ties_go_to_the_lower_face_id():
    verts = [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]
    faces = [[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]      # the same square twice
    gb = gbuffer_of(ortho_scene(verts, faces), 16, 16)
    assert gb.covered.all()
    assert set(np.unique(gb.face_id)) == {0, 1}


def test_perspective_correct_positions_lie_on_pixel_rays():
    # A tilted plane seen in perspective: the interpolated eye-space position of
    # every covered pixel must lie on that pixel's ray and on the plane.
    w, h = 64, 48
    mesh = shapes.plane(3.0)
    model = clshade.transforms.rotation(50, (1, 0, 0.3))
    scene = simple_scene(mesh=mesh, model=model, camera=clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0), fov_y=60))
    gb = gbuffer_of(scene, w, h)
    proj = scene.camera.projection_matrix(w / h)
    ys, xs = np.nonzero(gb.covered)
    p = gb.position[ys, xs]
    ndc_x = (xs + 0.5) / w * 2 - 1
    ndc_y = 1 - (ys + 0.5) / h * 2
    # Vertices are snapped to 1/256 pixel, so rays may miss by that much (in NDC: 2 / (256 w)).
    np.testing.assert_allclose(proj[0, 0] * p[:, 0] / -p[:, 2], ndc_x, atol=2.0 / (256 * w))
    np.testing.assert_allclose(proj[1, 1] * p[:, 1] / -p[:, 2], ndc_y, atol=2.0 / (256 * h))
    # on the plane: (p - origin) . n = 0 in eye space
    eye_geom = eye_space_geometry(scene)
    n = eye_geom.face_normals[0]
    np.testing.assert_allclose((p - eye_geom.vertices[0]) @ n, 0.0, atol=1e-9)
    b = gb.barycentric[ys, xs]
    np.testing.assert_allclose(b.sum(axis=1), 1.0, atol=1e-12)
    assert b.min() >= -1e-12 and b.max() <= 1 + 1e-12


def test_near_plane_clipping_keeps_the_visible_part():
    # A floor that extends behind the camera: clipped at the near plane, never
    # dropped, and the visible part is exactly the pixels whose rays hit the floor.
    w, h = 48, 36
    floor = clshade.Object(shapes.plane(40.0), model=translation((0, -1, 0)))
    cam = clshade.Camera.look_at((0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=60, near=0.1, far=100)
    gb = gbuffer_of(clshade.Scene([floor], [clshade.PointLight((0, 3, 0))], cam), w, h)
    assert gb.covered.any()
    p = gb.position[gb.covered]
    assert np.all(np.isfinite(p))
    np.testing.assert_allclose(p[:, 1], -1.0, atol=1e-9)
    # Ray through pixel row y hits y = -1 within the floor (|x|, |z| < 20) iff it points down enough.
    proj = cam.projection_matrix(w / h)
    ys, xs = np.mgrid[0:h, 0:w]
    dy = (1 - (ys + 0.5) / h * 2) / proj[1, 1]
    dx = ((xs + 0.5) / w * 2 - 1) / proj[0, 0]
    with np.errstate(divide="ignore"):
        t = np.where(dy < 0, -1.0 / dy, np.inf)            # ray (dx, dy, -1) * t
    hit = (t * 1.0 <= 20) & (np.abs(dx * t) <= 20)
    assert np.array_equal(gb.covered, hit)


def test_far_plane_cuts_fragments():
    cam_near = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), far=100)
    cam_cut = clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), far=3.5)
    a = gbuffer_of(simple_scene(camera=cam_near), 32, 32)
    b = gbuffer_of(simple_scene(camera=cam_cut), 32, 32)
    assert a.covered.sum() > b.covered.sum() > 0
    assert np.all(-b.position[b.covered][:, 2] <= 3.5 + 1e-6)


def test_depth_is_window_depth():
    gb = gbuffer_of(simple_scene(), 32, 32)
    assert gb.depth.dtype == np.float32
    assert np.all(gb.depth[~gb.covered] == 1.0)
    d = gb.depth[gb.covered]
    assert 0 < d.min() and d.max() < 1


def test_same_input_gives_bitwise_identical_gbuffer():
    scene = simple_scene(mesh=shapes.torus())
    a, b = gbuffer_of(scene, 80, 60, np.float32), gbuffer_of(scene, 80, 60, np.float32)
    for field in ("face_id", "material_id", "depth", "position_planes", "normal_planes", "bary_planes"):
        assert np.array_equal(getattr(a, field), getattr(b, field)), field


@pytest.mark.parametrize("threads", [1, 2, 3])
def test_gbuffer_does_not_depend_on_blocks_or_threads(monkeypatch, threads):
    # Small blocks: several per thread, and a mesh with faces the near plane
    # cuts (the camera sits in the torus's hole, the near plane in the ring)
    # spread over several blocks.
    from clshade import raster
    scene = simple_scene(mesh=shapes.torus())
    scene = clshade.Scene(scene.objects, scene.lights,
                          clshade.Camera.look_at((0.0, 0.0, 0.05), (0, 1, 0), (0, 0, 1), fov_y=70, near=0.7))
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    assert raster._project_vertices(geom, proj, 72, 72).clipped.size > 50
    whole = rasterize(geom, proj, 72, 72, threads=1)
    monkeypatch.setattr(raster, "BLOCK_FACES", 97)
    monkeypatch.setattr(raster, "MIN_BLOCK_FACES", 31)
    split = rasterize(geom, proj, 72, 72, threads=threads)
    assert whole.covered.sum() > 2000
    for field in ("face_id", "material_id", "depth", "position_planes", "normal_planes", "bary_planes"):
        assert np.array_equal(getattr(whole, field), getattr(split, field)), field


def test_raster_threads_from_the_environment(monkeypatch):
    from clshade import raster
    monkeypatch.setenv("CLSHADE_RASTER_THREADS", "3")
    assert raster.raster_threads() == 3
    monkeypatch.setenv("CLSHADE_RASTER_THREADS", "many")
    with pytest.raises(ValueError, match="CLSHADE_RASTER_THREADS"):
        raster.raster_threads()


def test_many_triangles_across_chunks(monkeypatch):
    # Force tiny batches so the chunked fragment loop is exercised; the result must not change.
    from clshade import raster
    scene = simple_scene(mesh=shapes.sphere(1.0, 48, 24))
    a = gbuffer_of(scene, 64, 64)
    monkeypatch.setattr(raster, "CHUNK_FRAGMENTS", 97)
    monkeypatch.setattr(raster, "CHUNK_ROWS", 53)
    b = gbuffer_of(scene, 64, 64)
    assert np.array_equal(a.face_id, b.face_id)
    assert np.array_equal(a.position_planes, b.position_planes)


def torus_now_and_later(dtype, **later_args):
    """(geometry, projection, G-buffer made whole, G-buffer made with later_args) of a torus, 64x64."""
    scene = simple_scene(mesh=shapes.torus())
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    return (geom, proj, rasterize(geom, proj, 64, 64, dtype=dtype),
            rasterize(geom, proj, 64, 64, dtype=dtype, **later_args))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_attribute_planes_made_later_match_those_made_now(dtype):
    # Gouraud and flat frames leave position and normal planes to their first
    # use; both are made from the stored barycentric planes in the planes'
    # dtype, so they agree bit for bit.
    _, _, now, later = torus_now_and_later(dtype, attributes=False)
    assert later.pending == {"position", "normal"}                     # nothing interpolated yet
    assert np.array_equal(now.bary_planes, later.bary_planes) and np.array_equal(now.face_id, later.face_id)
    for field in ("position_planes", "normal_planes"):
        a, b = getattr(now, field), getattr(later, field)
        assert b.dtype == dtype and b.shape == a.shape
        assert np.array_equal(a, b), field
        assert np.all(b[:, ~later.covered] == 0)


def test_gouraud_frames_still_offer_positions_and_normals(renderer):
    scene = simple_scene()
    phong = renderer.render(scene, 48, 40, shading="phong")
    gouraud = renderer.render(scene, 48, 40, shading="gouraud")
    np.testing.assert_allclose(gouraud.gbuffer.position, phong.gbuffer.position, atol=1e-6)
    np.testing.assert_allclose(gouraud.gbuffer.normal, phong.gbuffer.normal, atol=1e-6)


def test_gbuffer_needs_its_planes_or_a_way_to_make_them():
    from clshade.raster import GBuffer
    z = np.zeros((2, 2))
    with pytest.raises(TypeError, match="interpolate"):
        GBuffer(z, z, z, bary_planes=np.zeros((3, 2, 2)))
    with pytest.raises(TypeError, match="barycentrics"):
        GBuffer(z, z, z, z, z)
    with pytest.raises(TypeError, match="dtype"):
        GBuffer(z, z, z, z, z, barycentrics=lambda: z)


def test_gbuffer_pickles_with_its_planes():
    import pickle
    scene = simple_scene()
    geom = eye_space_geometry(scene)
    gb = rasterize(geom, scene.camera.projection_matrix(1.0), 32, 32, attributes=False)
    back = pickle.loads(pickle.dumps(gb))
    now = rasterize(geom, scene.camera.projection_matrix(1.0), 32, 32)
    for field in ("face_id", "depth", "position_planes", "normal_planes", "bary_planes"):
        np.testing.assert_allclose(getattr(back, field), getattr(now, field), atol=1e-6, err_msg=field)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_barycentrics_made_later_are_those_made_now(dtype):
    # flat frames leave the barycentric planes (and the attributes) to their
    # first use, which rasterizes again: the same planes, bit for bit
    geom, proj, now, later = torus_now_and_later(dtype, attributes=False, barycentrics=False)
    assert "barycentric" in later.pending and later.dtype == dtype
    for field in ("face_id", "material_id", "depth"):
        assert np.array_equal(getattr(now, field), getattr(later, field)), field
    for field in ("bary_planes", "position_planes", "normal_planes"):
        assert np.array_equal(getattr(now, field), getattr(later, field)), field
    with pytest.raises(ValueError, match="barycentrics"):
        rasterize(geom, proj, 8, 8, attributes=True, barycentrics=False)


def test_gbuffer_with_lazy_barycentrics_pickles_with_them():
    import pickle
    scene = simple_scene()
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    gb = rasterize(geom, proj, 32, 32, attributes=False, barycentrics=False)
    back = pickle.loads(pickle.dumps(gb))
    now = rasterize(geom, proj, 32, 32)
    for field in ("face_id", "depth", "position_planes", "normal_planes", "bary_planes"):
        assert np.array_equal(getattr(back, field), getattr(now, field)), field


def test_gbuffer_with_depth_left_for_later_pickles_with_it():
    import pickle
    scene = simple_scene()
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    back = pickle.loads(pickle.dumps(rasterize(geom, proj, 32, 32, depth=False)))
    assert "depth" not in back.pending
    assert np.array_equal(back.depth, rasterize(geom, proj, 32, 32).depth)
    with pytest.raises(TypeError, match="later_depth"):
        from clshade.raster import GBuffer
        z = np.zeros((2, 2))
        GBuffer(z, z, None, z, z, bary_planes=np.zeros((3, 2, 2)))


@pytest.mark.parametrize("shading", ["phong", "gouraud", "flat"])
def test_frames_leave_the_depth_plane_unless_the_outline_reads_it(renderer, shading):
    # no shading mode reads depth: a frame leaves it to its first use (the same
    # plane as rasterize makes); a frame with an outline has it made
    scene = simple_scene(mesh=shapes.torus())
    frame = renderer.render(scene, 48, 40, shading=shading)
    assert "depth" in frame.gbuffer.pending
    geom = eye_space_geometry(scene, cull_hidden=renderer.skip_hidden_faces)
    made = rasterize(geom, scene.camera.projection_matrix(48 / 40), 48, 40)
    assert np.array_equal(frame.gbuffer.depth, made.depth)
    outlined = renderer.render(scene, 48, 40, shading=shading, outline=True)
    assert "depth" not in outlined.gbuffer.pending
    assert np.array_equal(outlined.gbuffer.depth, made.depth)


def test_a_flat_frame_relit_per_pixel_equals_a_phong_render(renderer):
    scene = simple_scene(mesh=shapes.torus())
    flat = renderer.render(scene, 64, 48, shading="flat")
    assert "barycentric" in flat.gbuffer.pending                     # flat shading read face ids only
    relit = renderer.render(scene, 64, 48, shading="phong", gbuffer=flat.gbuffer)
    assert np.array_equal(relit.color, renderer.render(scene, 64, 48, shading="phong").color)


def test_thread_pool_map_keeps_the_order_and_waits_for_every_item_before_raising():
    # _map runs items on the pool's workers and the caller's thread; an item that
    # raises is raised only once the other items are done (they may write into
    # buffers the caller hands on after)
    import threading
    import time
    from clshade import raster
    with raster._pool(3) as pool:
        assert pool.workers == 2
        ran_on = set()

        def square(i):
            ran_on.add(threading.get_ident())
            time.sleep(0.002)
            return i * i
        assert raster._map(pool, square, range(24)) == [i * i for i in range(24)]
        assert len(ran_on) >= 2
        done = []

        def fails_first(i):
            if i == 0:
                raise ValueError("item 0")
            time.sleep(0.005)
            done.append(i)
        with pytest.raises(ValueError, match="item 0"):
            raster._map(pool, fails_first, range(10))
        assert sorted(done) == list(range(1, 10))
    with raster._pool(1) as none:
        assert none is None
        assert raster._map(none, lambda i: -i, range(3)) == [0, -1, -2]
