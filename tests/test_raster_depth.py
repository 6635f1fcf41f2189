"""The depth-only scan (clshade.raster_depth, shadow maps) against the numpy
reference rasterizer's G-buffer (backend="numpy", which shares no code with
it): the same depth bit for bit, covered exactly where the G-buffer's face id
is set, whatever the scene (clipped, guard-band, tied, sub-pixel, random
triangles), the thread count, the band size or the span path; the linear
maps equal clshade.shadows.linear_depth of that depth, bit for bit."""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clshade import raster_compiled, raster_depth, shadows
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize

from test_raster_compiled import random_scene, scenes


def reference(scene, w, h, cull_hidden=True):
    geom = eye_space_geometry(scene, cull_hidden=cull_hidden)
    proj = scene.camera.projection_matrix(w / h)
    return geom, proj, rasterize(geom, proj, w, h, backend="numpy", attributes=False)


def depth_only(geom, proj, w, h, mode=raster_depth.WINDOW, near=0.0, far=1.0, threads=None):
    out = np.full((h, w), np.nan, np.float32)          # every pixel must be written
    raster_depth.depth_map(geom.vertices, proj, geom.faces, geom.hidden_faces, w, h, out, mode, near, far,
                           1e30, threads=threads)
    return out


def assert_same_depth(window, gb):
    covered = gb.face_id >= 0
    assert np.array_equal(np.isfinite(window), covered), f"{np.count_nonzero(np.isfinite(window) != covered)} px"
    assert np.all(window[~covered] == np.inf)
    # bytes, not values
    assert np.array_equal(window[covered].view(np.uint32), gb.depth[covered].view(np.uint32)), \
        f"{np.count_nonzero(window[covered] != gb.depth[covered])} pixels differ"


@pytest.mark.parametrize("name", list(scenes()))
def test_same_depth_as_the_gbuffer(name):
    scene, w, h = scenes()[name]
    geom, proj, gb = reference(scene, w, h)
    assert_same_depth(depth_only(geom, proj, w, h), gb)


@pytest.mark.parametrize("cull_hidden", [False, True])
def test_hidden_faces_left_out_the_same(cull_hidden):
    scene, w, h = scenes()["torus"]
    geom, proj, gb = reference(scene, w, h, cull_hidden)
    assert (geom.hidden_faces is not None) == cull_hidden
    assert_same_depth(depth_only(geom, proj, w, h), gb)


@pytest.mark.parametrize("perspective", [True, False])
@pytest.mark.parametrize("name", ["near plane through the sphere", "huge tilted plane (guard band)",
                                  "camera in the torus's hole", "several objects"])
def test_linear_maps_are_linear_depth_of_the_gbuffer(name, perspective):
    scene, w, h = scenes()[name]
    geom, proj, gb = reference(scene, w, h)
    near, far = (0.05, 40.0) if perspective else (0.5, 12.0)
    face = shadows._Face(np.eye(4), proj, near, far, perspective)
    want = shadows.linear_depth(gb.depth, gb.face_id >= 0, face)
    got = depth_only(geom, proj, w, h, raster_depth.PERSPECTIVE if perspective else raster_depth.ORTHOGRAPHIC,
                     near, far)
    assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
    assert (got < 1e30).any()
    assert (got == np.float32(1e30)).any() == (gb.face_id < 0).any()


@pytest.mark.parametrize("band_shift", [0, 3, 6])
@pytest.mark.parametrize("threads", [1, 3])
def test_every_thread_count_and_band(monkeypatch, threads, band_shift):
    scene, w, h = scenes()["camera in the torus's hole"]
    geom, proj, gb = reference(scene, w, h)
    monkeypatch.setattr(raster_compiled, "BAND_SHIFT", band_shift)
    assert_same_depth(depth_only(geom, proj, w, h, threads=threads), gb)


@pytest.mark.parametrize("chunk, room", [(1, "none"), (5, "usual"), (8192, "none")])
@pytest.mark.parametrize("threads", [1, 3])
def test_passes_in_chunks_and_lists_made_room_for(monkeypatch, chunk, room, threads):
    # the depth maps make their band lists as the G-buffer does (raster_compiled.band_lists):
    # down to one face a chunk, handing back to clip or to make room for the lists
    monkeypatch.setattr(raster_compiled, "PASS_CHUNK", chunk)
    if room == "none":
        monkeypatch.setattr(raster_compiled, "_items_capacity", lambda n_faces, n_bands: 0)
    for name in ("camera in the torus's hole", "huge tilted plane (guard band)", "torus"):
        scene, w, h = scenes()[name]
        geom, proj, gb = reference(scene, w, h)
        assert_same_depth(depth_only(geom, proj, w, h, threads=threads), gb)


@pytest.mark.parametrize("small_box", [0, 2, 10 ** 6])
@pytest.mark.parametrize("name", ["pixel-centre fan (fill rule)", "slivers and zero-area triangles",
                                  "huge tilted plane (guard band)", "sub-pixel triangles"])
def test_both_span_paths(monkeypatch, name, small_box):
    monkeypatch.setattr(raster_compiled, "SMALL_BOX", small_box)
    scene, w, h = scenes()[name]
    geom, proj, gb = reference(scene, w, h)
    assert_same_depth(depth_only(geom, proj, w, h), gb)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_scene(), threads=st.sampled_from([1, 2]))
def test_random_meshes_and_cameras(case, threads):
    scene, w, h = case
    geom, proj, gb = reference(scene, w, h)
    assert_same_depth(depth_only(geom, proj, w, h, threads=threads), gb)


def test_bad_output_array_is_an_error():
    scene, w, h = scenes()["sphere"]
    geom = eye_space_geometry(scene)
    with pytest.raises(ValueError, match="C-contiguous"):
        raster_depth.depth_map(geom.vertices, np.eye(4), geom.faces, None, w, h, np.zeros((h, w + 1), np.float32))


def test_turned_away_compiled_and_numpy_agree(monkeypatch):
    from clshade import shapes
    mesh = shapes.torus()
    normal, offset, size = mesh.outward_planes
    for viewpoint, directional in (((0.3, 2.0, 0.1), False), ((0.0, 0.0, 0.0), False), ((0.2, -1.0, 0.4), True)):
        compiled = shadows._turned_away(normal, offset, size, np.array(viewpoint), directional)
        monkeypatch.setattr(shadows, "_compiled", lambda: None)
        plain = shadows._turned_away(normal, offset, size, np.array(viewpoint), directional)
        monkeypatch.undo()
        assert np.array_equal(compiled, plain)
        assert 0 < compiled.sum() < compiled.size
