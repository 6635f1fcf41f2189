"""The compiled rasterizer (backend="numba", the default) against the numpy
reference (backend="numpy"): the same G-buffer bit for bit, whatever the
scene, the dtype, the thread count or the band size; the fallback to numpy
where numba cannot be used; numba's cache in a read-only install."""
import dataclasses
import inspect
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import clshade
from clshade import fallback, raster, shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize
from clshade.transforms import rotation, scaling, translation

from conftest import simple_scene

FIELDS = ("face_id", "material_id", "depth", "bary_planes", "position_planes", "normal_planes")


def assert_bitwise_equal(a, b, fields=FIELDS):
    for field in fields:
        x, y = getattr(a, field), getattr(b, field)
        assert x.dtype == y.dtype and x.shape == y.shape, field
        # bytes, not values: -0.0 and 0.0 differ, and so would two NaNs
        assert np.array_equal(np.ascontiguousarray(x).view(np.uint8), np.ascontiguousarray(y).view(np.uint8)), \
            f"{field}: {np.count_nonzero(x != y)} pixels differ"


def both_backends(scene, w, h, dtype=np.float32, cull_hidden=True, **kw):
    """(numpy G-buffer, numba G-buffer) of scene, after checking they are the same bit for bit."""
    geom = eye_space_geometry(scene, cull_hidden=cull_hidden)
    proj = scene.camera.projection_matrix(w / h)
    ref = rasterize(geom, proj, w, h, dtype=dtype, backend="numpy", **kw)
    got = rasterize(geom, proj, w, h, dtype=dtype, backend="numba", **kw)
    assert (ref.rasterizer, got.rasterizer) == ("numpy", "numba")
    assert_bitwise_equal(ref, got)
    return ref, got


def ortho(mesh, height=2.0, near=1.0, far=10.0, **kw):
    cam = clshade.Camera.orthographic((0, 0, 5), (0, 0, 0), (0, 1, 0), height=height, near=near, far=far)
    return simple_scene(mesh=mesh, camera=cam, **kw)


def sliver_plane():
    """A fan of slivers sharing an apex, zero-area triangles, repeated vertex ids
    (as tests/test_hardcases.py builds it)."""
    n = 24
    xs = np.linspace(-1, 1, n + 1)
    verts = [[x, -1.0, 0.0] for x in xs] + [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0], [0.5, 0.5, 0.0]]
    top, dup, extra = n + 1, n + 2, n + 3
    faces = [[i, i + 1, top] for i in range(n)] + [[0, n // 2, n], [top, dup, top], [extra, extra, extra]]
    return clshade.Mesh(np.asarray(verts), np.asarray(faces))


def pixel_fan(w, h, n=12, centre=(20.5, 20.5), radius=17.0):
    """Triangle fan with vertices on pixel centres (the fill rule decides shared edges)."""
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    rim = np.stack([np.round(centre[0] + radius * np.cos(ang)) + 0.5,
                    np.round(centre[1] + radius * np.sin(ang)) + 0.5], axis=1)
    pts = np.vstack([centre, rim])
    verts = np.array([[x / w * 2 - 1, 1 - y / h * 2, 0.0] for x, y in pts])
    return clshade.Mesh(verts, np.array([[0, 1 + i, 1 + (i + 1) % n] for i in range(n)]))


def scenes():
    """name -> (scene, width, height): the kinds of scene the test suite builds."""
    big = shapes.plane(4.0)
    square = clshade.Mesh(np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]], float),
                          np.array([[0, 1, 2], [0, 2, 3], [0, 1, 2], [0, 2, 3]]))      # the same square twice
    lights = [clshade.PointLight((0, 0, 5))]
    return {
        "sphere": (simple_scene(), 64, 48),
        "torus": (simple_scene(mesh=shapes.torus()), 80, 60),
        "sphere far cut": (simple_scene(camera=clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0), far=3.5)),
                           32, 32),
        "near plane through the sphere": (simple_scene(camera=clshade.Camera.look_at((0, 0, 0.9), (0, 0, 0),
                                                                                     (0, 1, 0), near=0.5)), 48, 36),
        "camera inside a sphere": (simple_scene(mesh=shapes.sphere(2.0, 32, 16), camera=clshade.Camera.look_at(
            (0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=90, near=0.05)), 40, 30),
        "camera in the torus's hole": (simple_scene(mesh=shapes.torus(), camera=clshade.Camera.look_at(
            (0.0, 0.0, 0.05), (0, 1, 0), (0, 0, 1), fov_y=70, near=0.7)), 72, 72),
        "floor behind the camera (near plane)": (clshade.Scene(
            [clshade.Object(shapes.plane(40.0), model=translation((0, -1, 0)))], [clshade.PointLight((0, 3, 0))],
            clshade.Camera.look_at((0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=60, near=0.1, far=100)), 48, 36),
        "huge tilted plane (guard band)": (clshade.Scene(
            [clshade.Object(shapes.plane(1000.0), model=translation((3, 0, -5)) @ rotation(80, (1, 0.2, 0)))],
            lights, clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0))), 64, 48),
        "slivers and zero-area triangles": (ortho(sliver_plane(), near=1, far=5), 48, 48),
        "pixel-centre fan (fill rule)": (ortho(pixel_fan(42, 42)), 42, 42),
        "coincident squares (depth ties)": (ortho(square), 16, 16),
        "sub-pixel triangles": (simple_scene(mesh=shapes.sphere(1.0, 200, 100)), 40, 40),
        "two planes, near first": (clshade.Scene(
            [clshade.Object(big, model=translation((0, 0, 1.0)) @ rotation(90, (1, 0, 0))),
             clshade.Object(big, model=translation((0, 0, -1.0)) @ rotation(90, (1, 0, 0)))],
            lights, clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0))), 32, 32),
        "tilted plane in perspective": (simple_scene(mesh=shapes.plane(3.0), model=rotation(50, (1, 0, 0.3)),
                                                     camera=clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0),
                                                                                   fov_y=60)), 64, 48),
        "far from the origin": (simple_scene(
            mesh=shapes.torus(1.0, 0.4, 32, 16), model=translation((1e7, -1e7, 1e7)),
            camera=clshade.Camera.look_at((1e7, 0.5 - 1e7, 1e7 + 3.5), (1e7, -1e7, 1e7), (0, 1, 0))), 64, 48),
        "scaled, rotated sphere": (simple_scene(mesh=shapes.sphere(0.5, 20, 10),
                                                model=translation((0.3, -0.2, 0)) @ rotation(30, (1, 1, 0.2))
                                                @ scaling((1.5, 0.5, 1.0)),
                                                camera=clshade.Camera.look_at((0, 0, 6), (0, 0, 0), (0, 1, 0))),
                                   48, 48),
        "several objects": (clshade.Scene([clshade.Object(shapes.sphere(), model=translation((-1, 0, 0))),
                                           clshade.Object(shapes.torus(), model=translation((1, 0, 0))),
                                           clshade.Object(shapes.cube(), model=translation((0, 0, -1)))],
                                          lights, clshade.Camera.look_at((0, 1, 5), (0, 0, 0), (0, 1, 0))), 70, 50),
        "one pixel": (simple_scene(), 1, 1),
        "one row": (simple_scene(), 37, 1),
        "tall and narrow": (simple_scene(mesh=shapes.torus()), 3, 61),
    }


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("name", list(scenes()))
def test_same_gbuffer_as_numpy(name, dtype):
    scene, w, h = scenes()[name]
    ref, _ = both_backends(scene, w, h, dtype)
    if name not in ("sphere far cut",) and w * h > 1:
        assert ref.covered.any()            # the comparison is about something


SCENE_FILES = sorted((Path(__file__).parent.parent / "scenes").glob("*.toml"))


@pytest.mark.parametrize("path", SCENE_FILES, ids=[p.name for p in SCENE_FILES])
def test_same_gbuffer_as_numpy_for_the_scene_files(path):
    from clshade import scenefile
    sf = scenefile.load(path)
    ref, _ = both_backends(sf.scene, sf.width // 4, sf.height // 4)
    assert ref.covered.any()


def test_the_scenes_reach_the_cases_they_name():
    # the clipped and tie scenes do clip and tie (else their comparisons would prove less)
    geometry = {name: (eye_space_geometry(s), s.camera.projection_matrix(w / h), w, h)
                for name, (s, w, h) in scenes().items()}
    for name in ("camera in the torus's hole", "floor behind the camera (near plane)",
                 "huge tilted plane (guard band)"):
        assert raster._project_vertices(*geometry[name]).clipped.size > 0, name
    clip = raster._project_vertices(*geometry["huge tilted plane (guard band)"]).clip
    assert ((np.abs(clip[:, :2]) > raster.GUARD_BAND * clip[:, 3:]).any(axis=1) & (clip[:, 3] > 0)).any()
    ties = rasterize(*geometry["coincident squares (depth ties)"])
    assert set(np.unique(ties.face_id)) == {0, 1}


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hidden_faces_drawn_or_skipped_the_same(dtype):
    scene = simple_scene(mesh=shapes.torus())
    both_backends(scene, 64, 48, dtype, cull_hidden=False)
    both_backends(scene, 64, 48, dtype, cull_hidden=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_planes_left_for_later_are_the_same(dtype):
    scene = simple_scene(mesh=shapes.torus())
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(64 / 48)
    now = rasterize(geom, proj, 64, 48, dtype=dtype, backend="numpy")
    for later in ({"attributes": False}, {"attributes": False, "barycentrics": False}):
        ref = rasterize(geom, proj, 64, 48, dtype=dtype, backend="numpy", **later)
        got = rasterize(geom, proj, 64, 48, dtype=dtype, **later)
        assert "position" in got.pending and ("barycentric" in got.pending) == ("barycentrics" in later)
        assert_bitwise_equal(ref, got)          # the planes made on first use
        assert_bitwise_equal(now, got)


@pytest.mark.parametrize("name", ["sphere", "camera in the torus's hole", "huge tilted plane (guard band)",
                                  "coincident squares (depth ties)", "several objects"])
@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_depth_left_for_later_is_the_depth_made_now(name, backend):
    # a frame without an outline leaves the depth plane to its first use, which
    # rasterizes again: that plane must be the one the first call would have made
    scene, w, h = scenes()[name]
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(w / h)
    now = rasterize(geom, proj, w, h, backend=backend)
    later = rasterize(geom, proj, w, h, backend=backend, depth=False, material_ids=False, attributes=False)
    assert later.rasterizer == backend and "depth" in later.pending and "depth" not in now.pending
    assert_bitwise_equal(now, later, ("face_id", "material_id", "bary_planes"))
    assert_bitwise_equal(now, later, ("depth",))
    assert "depth" not in later.pending
    assert later.depth is later.depth                   # made once, then kept


@pytest.mark.parametrize("band_shift", [0, 2, 6])
@pytest.mark.parametrize("threads", [1, 2, 4])
def test_same_gbuffer_for_every_thread_count_and_band(monkeypatch, threads, band_shift):
    from clshade import raster_compiled
    scene, w, h = scenes()["camera in the torus's hole"]
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(w / h)
    ref = rasterize(geom, proj, w, h, backend="numpy", threads=1)
    monkeypatch.setattr(raster_compiled, "BAND_SHIFT", band_shift)
    assert_bitwise_equal(ref, rasterize(geom, proj, w, h, threads=threads))


@pytest.mark.parametrize("chunk, room", [(1, "none"), (7, "none"), (64, "usual"), (8192, "none")])
@pytest.mark.parametrize("threads", [1, 3])
def test_passes_in_chunks_and_lists_made_room_for(monkeypatch, chunk, room, threads):
    # band_lists shares the vertices and faces out in chunks (here down to one face a
    # chunk), lays the band lists out chunk by chunk, and hands back to the caller where
    # faces need clipping or the lists need more room than it was given (room "none":
    # every frame): every way gives the numpy G-buffer
    from clshade import raster_compiled
    monkeypatch.setattr(raster_compiled, "PASS_CHUNK", chunk)
    if room == "none":
        monkeypatch.setattr(raster_compiled, "_items_capacity", lambda n_faces, n_bands: 0)
    for name in ("camera in the torus's hole", "huge tilted plane (guard band)", "sub-pixel triangles",
                 "coincident squares (depth ties)", "torus"):
        scene, w, h = scenes()[name]
        geom = eye_space_geometry(scene)
        proj = scene.camera.projection_matrix(w / h)
        assert_bitwise_equal(rasterize(geom, proj, w, h, backend="numpy", threads=1),
                             rasterize(geom, proj, w, h, threads=threads))


@pytest.mark.parametrize("vector_rows, row_box", [(False, 16), (True, 0), (True, 4), (True, 8), (True, 16)])
@pytest.mark.parametrize("small_box", [0, 2, 10 ** 6])
@pytest.mark.parametrize("name", ["camera in the torus's hole", "pixel-centre fan (fill rule)",
                                  "slivers and zero-area triangles", "huge tilted plane (guard band)",
                                  "sub-pixel triangles", "tall and narrow", "coincident squares (depth ties)"])
def test_both_span_paths_give_the_same_gbuffer(monkeypatch, name, small_box, vector_rows, row_box):
    # narrow triangles test every pixel of their box (or, with vector rows, a row of
    # it at a time, up to row_box columns), wider ones step their spans row by row:
    # each path alone gives the reference G-buffer (small_box has no effect with vector
    # rows; row_box 0 sends every triangle through the masked span steps)
    from clshade import raster_compiled
    monkeypatch.setattr(raster_compiled, "SMALL_BOX", small_box)
    monkeypatch.setattr(raster_compiled, "VECTOR_ROWS", vector_rows)
    monkeypatch.setattr(raster_compiled, "ROW_BOX", row_box)
    scene, w, h = scenes()[name]
    both_backends(scene, w, h)


def span_step_scenes():
    """name -> (scene, width, height): wide triangles whose spans' four-pixel steps
    (raster_compiled._span_step) meet every case: steps some of whose pixels are won
    and some lost (planes that cross, a far plane that loses to a near one drawn
    first), pixels beyond the far plane in the middle of a span, ties, and spans of
    every length (the last step overlapping the one before)."""
    big = shapes.plane(4.0)
    cam = clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0), far=8.0)
    lights = [clshade.PointLight((0, 0, 5))]
    crossing = [clshade.Object(big, model=rotation(90, (1, 0, 0)) @ rotation(a, (0, 0, 1))) for a in (25, -25)]
    return {
        "planes that cross": (clshade.Scene([clshade.Object(big, model=rotation(angle, (0, 1, 0))
                                                            @ rotation(90, (1, 0, 0))) for angle in (30, -30)],
                                            lights, cam), 61, 47),
        "planes that cross, the other way up": (clshade.Scene(crossing, lights, cam), 53, 41),
        "far plane drawn after the near one": (clshade.Scene(
            [clshade.Object(big, model=translation((0, 0, 1.0)) @ rotation(90, (1, 0, 0)) @ scaling(0.3)),
             clshade.Object(big, model=translation((0, 0, -1.0)) @ rotation(90, (1, 0, 0)))], lights, cam), 45, 45),
        "tilted plane through the far plane": (simple_scene(
            mesh=shapes.plane(40.0), model=rotation(75, (0, 1, 0.2)) @ rotation(90, (1, 0, 0)),
            camera=clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0), far=6.0)), 64, 48),
        "coincident squares (depth ties)": scenes()["coincident squares (depth ties)"][:1] + (37, 29),
        # face 0 is clipped (it reaches past the guard band), so its pieces come after face 1, a
        # small triangle in the same plane z = -3: where they tie, the piece must win (lower id)
        "clipped face tying with a later one": (clshade.Scene([clshade.Object(clshade.Mesh(
            np.array([[-3000.0, -2000.0, -3.0], [3000.0, -2000.0, -3.0], [0.0, 3000.0, -3.0],
                      [-1.0, -0.8, -3.0], [1.2, -0.7, -3.0], [0.1, 1.0, -3.0]]), np.array([[0, 1, 2], [3, 4, 5]])))],
            lights, clshade.Camera.look_at((0, 0, 0), (0, 0, -1), (0, 1, 0), fov_y=60, near=0.5, far=20)), 64, 48),
        "pixel-centre fan (fill rule)": scenes()["pixel-centre fan (fill rule)"],
    }


@pytest.mark.parametrize("small_box, vector_rows, row_box", [(0, False, 16), (8, False, 16), (8, True, 16),
                                                            (8, True, 0)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("name", list(span_step_scenes()))
def test_spans_four_pixels_at_a_time_give_the_same_gbuffer(monkeypatch, name, dtype, small_box, vector_rows,
                                                           row_box):
    # the four-pixel span steps (small_box 0: every triangle through them) and, with
    # vector rows, the eight-pixel masked ones (row_box 0: every triangle through them)
    from clshade import raster_compiled
    monkeypatch.setattr(raster_compiled, "SMALL_BOX", small_box)
    monkeypatch.setattr(raster_compiled, "VECTOR_ROWS", vector_rows)
    monkeypatch.setattr(raster_compiled, "ROW_BOX", row_box)
    scene, w, h = span_step_scenes()[name]
    ref, _ = both_backends(scene, w, h, dtype, cull_hidden=False)
    assert ref.covered.mean() > 0.2, name                               # about something
    if "cross" in name or "after" in name or "ties" in name:
        # pixels that two parts of the scene reach, which one of them loses (or ties): its
        # objects, or the two copies of the one mesh's square
        if len(scene.objects) > 1:
            parts = [[o] for o in scene.objects]
        else:
            mesh = scene.objects[0].mesh
            half = mesh.faces.shape[0] // 2
            parts = [[clshade.Object(clshade.Mesh(mesh.vertices, mesh.faces[s]))] for s in (slice(None, half),
                                                                                          slice(half, None))]
        fragments = sum(rasterize(eye_space_geometry(clshade.Scene(part, scene.lights, scene.camera)),
                                  scene.camera.projection_matrix(w / h), w, h).covered.astype(int) for part in parts)
        assert (fragments > 1).any(), name
    if "tying" in name:
        alone = rasterize(eye_space_geometry(clshade.Scene([clshade.Object(clshade.Mesh(
            scene.objects[0].mesh.vertices[3:], np.array([[0, 1, 2]])))], scene.lights, scene.camera)),
            scene.camera.projection_matrix(w / h), w, h, backend="numpy")
        assert np.array_equal(ref.depth[alone.covered], alone.depth[alone.covered])       # they tie
        assert (ref.face_id[alone.covered] == 0).all()
    if "tilted" in name:
        # rows that the far plane cuts short: pixels it removes beside pixels it keeps
        far = dataclasses.replace(scene.camera, far=1000.0)
        uncut = rasterize(eye_space_geometry(clshade.Scene(scene.objects, scene.lights, far)),
                          far.projection_matrix(w / h), w, h).covered
        assert ((uncut & ~ref.covered).any(axis=1) & ref.covered.any(axis=1)).any()


def test_concurrent_calls_from_several_threads():
    # a Renderer may be shared by threads: each call has its own buffers and tasks
    from concurrent.futures import ThreadPoolExecutor
    cases = [scenes()[name] for name in ("torus", "camera in the torus's hole", "sub-pixel triangles", "sphere")]
    inputs = [(eye_space_geometry(s), s.camera.projection_matrix(w / h), w, h) for s, w, h in cases]
    refs = [rasterize(*args, backend="numpy") for args in inputs]
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda k: rasterize(*inputs[k % 4], threads=2), range(16)))
    for k, got in enumerate(results):
        assert_bitwise_equal(refs[k % 4], got)


@pytest.mark.skipif(not hasattr(os, "fork"), reason="no fork here")
def test_forked_child_rasterizes_with_threads():
    # the thread pool kept between calls is the parent's: a forked child,
    # which has none of its threads, makes its own (else it would wait for ever)
    import multiprocessing
    scene, w, h = scenes()["torus"]
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(w / h)
    ref = rasterize(geom, proj, w, h, backend="numpy", threads=2)
    rasterize(geom, proj, w, h, threads=2)
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        for backend in ("numpy", "numba"):
            got = pool.apply_async(rasterize, (geom, proj, w, h), {"threads": 2, "backend": backend}).get(timeout=120)
            assert_bitwise_equal(ref, got)


def test_scratch_buffers_reused_across_sizes(monkeypatch):
    # kept scratch buffers serve later, smaller and larger frames: what a
    # buffer held before never shows in a G-buffer; no more than SCRATCH_KEEP is kept
    from clshade import raster_compiled
    monkeypatch.setattr(raster_compiled, "_SCRATCH", raster_compiled._ScratchPool())
    monkeypatch.setattr(raster_compiled, "SCRATCH_KEEP", 1 << 20)
    for name in ("sub-pixel triangles", "pixel-centre fan (fill rule)", "torus", "sub-pixel triangles", "one pixel"):
        scene, w, h = scenes()[name]
        both_backends(scene, w, h)
        kept = sum(b.size for b in raster_compiled._SCRATCH._free)
        assert 0 < kept <= 1 << 20


def test_thread_count_from_the_environment(monkeypatch):
    scene, w, h = scenes()["torus"]
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(w / h)
    ref = rasterize(geom, proj, w, h, backend="numpy")
    for n in ("1", "3"):
        monkeypatch.setenv("CLSHADE_RASTER_THREADS", n)
        assert_bitwise_equal(ref, rasterize(geom, proj, w, h))


def test_no_faces_in_view():
    scene = simple_scene(camera=clshade.Camera.look_at((0, 0, 4), (0, 0, 8), (0, 1, 0)))     # looking away
    ref, got = both_backends(scene, 16, 12)
    assert not got.covered.any() and np.all(got.depth == 1) and np.all(got.bary_planes == 0)


def test_unknown_backend_is_an_error_naming_it():
    scene = simple_scene()
    with pytest.raises(ValueError, match="backend"):
        rasterize(eye_space_geometry(scene), scene.camera.projection_matrix(1.0), 8, 8, backend="cuda")


@st.composite
def random_scene(draw):
    """Random triangles around and behind a random camera: clipped, sliver,
    sub-pixel, coincident (repeated faces) and degenerate ones."""
    n_vertices = draw(st.integers(3, 24))
    coord = st.floats(-4, 4, allow_nan=False, width=32)
    verts = np.array(draw(st.lists(st.tuples(coord, coord, coord), min_size=n_vertices, max_size=n_vertices)))
    index = st.integers(0, n_vertices - 1)
    faces = draw(st.lists(st.tuples(index, index, index), min_size=1, max_size=40))
    faces += draw(st.lists(st.sampled_from(faces), max_size=4))          # coincident copies
    if draw(st.booleans()):                                               # some vertices on a coarse lattice
        verts = np.round(verts * 4) / 4
    eye = draw(st.tuples(coord, coord, coord))
    at = draw(st.tuples(coord, coord, coord))
    if np.linalg.norm(np.subtract(eye, at)) < 1e-2 or np.linalg.norm(np.cross(np.subtract(at, eye), (0, 1, 0))) < 1e-3:
        at = (eye[0], eye[1], eye[2] - 1.0)
    near = draw(st.sampled_from([0.01, 0.1, 1.0]))
    far = draw(st.sampled_from([5.0, 100.0]))
    if draw(st.booleans()):
        camera = clshade.Camera.look_at(eye, at, (0, 1, 0), fov_y=draw(st.floats(10, 120)), near=near, far=far)
    else:
        camera = clshade.Camera.orthographic(eye, at, (0, 1, 0), height=draw(st.floats(0.1, 10)), near=near, far=far)
    scene = clshade.Scene([clshade.Object(clshade.Mesh(verts, np.array(faces)))], [clshade.PointLight((0, 0, 5))],
                          camera)
    return scene, draw(st.integers(1, 40)), draw(st.integers(1, 40))


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=random_scene(), dtype=st.sampled_from([np.float32, np.float64]), threads=st.sampled_from([1, 2]),
       vector_rows=st.booleans(), row_box=st.sampled_from([0, 8, 16]))
def test_random_meshes_and_cameras(case, dtype, threads, vector_rows, row_box):
    from clshade import raster_compiled
    scene, w, h = case
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(raster_compiled, "VECTOR_ROWS", vector_rows)
        patch.setattr(raster_compiled, "ROW_BOX", row_box)
        both_backends(scene, w, h, dtype, threads=threads)


@pytest.mark.parametrize("vector_rows", [False, True])
@pytest.mark.parametrize("sphere", [(0.7, 64, 32), (2.0, 12, 6)])
@pytest.mark.parametrize("width, height", [(40, 40), (37, 16), (33, 17), (61, 5)])
def test_narrow_boxes_at_the_last_pixels_of_a_band(monkeypatch, vector_rows, sphere, width, height):
    # small triangles (and, on the coarse sphere, boxes up to 24 pixels wide: the 16-lane
    # rows and the masked span steps) over the image's right and bottom edges: a vector
    # step's lanes reach past the box, the image's last column and the band's last pixel
    # (the band buffers' slack), and only the box's covered pixels may change
    from clshade import raster_compiled
    monkeypatch.setattr(raster_compiled, "VECTOR_ROWS", vector_rows)
    half_height = 4 * np.tan(np.radians(22.5))      # simple_scene's camera: 4 away, 45 degrees
    corner = translation((half_height * width / height, -half_height, 0))
    scene = simple_scene(mesh=shapes.sphere(*sphere), model=corner)    # centred on the bottom right corner
    ref, _ = both_backends(scene, width, height)
    assert ref.covered[-1, -1] and not ref.covered[0, 0]


def test_setups_made_in_lanes_are_the_one_triangle_setups():
    # scan_bands sets its triangles up SETUP_LANES at a time (_setup_lanes, a loop the
    # compiler vectorises); each lane must hold what _setup_in_band gives that triangle
    # alone, bit for bit: random corners on and off the image, and the hard ones (zero
    # area, repeated corners, horizontal and vertical edges, boxes between pixel centres)
    import numba
    from clshade import raster_compiled as rc
    n = rc.SETUP_LANES

    @numba.njit(error_model="numpy")        # as the rasterizer: a zero area divides to inf, unused
    def in_lanes(lanes, width, height, gy0, gy1):
        rc._setup_lanes(lanes, width, height, gy0, gy1)

    @numba.njit(error_model="numpy")        # as the rasterizer: a zero area divides to inf, unused
    def one_at_a_time(lanes, width, height, gy0, gy1, out):
        for i in range(n):
            (area, x0, y0, bw, row_a, row_b, e0, bias0, sx0, sy0, e1, bias1, sx1, sy1, e2, bias2, sx2, sy2,
             z0, zx, zy) = rc._setup_in_band(lanes[i], lanes[n + i], lanes[3 * n + i], lanes[4 * n + i],
                                             lanes[5 * n + i], lanes[7 * n + i], lanes[8 * n + i],
                                             lanes[9 * n + i], lanes[11 * n + i], width, height, gy0, gy1)
            values = (area, float(x0), float(y0), float(bw), float(row_a), float(row_b), e0, bias0, sx0, sy0, e1, bias1, sx1, sy1, e2, bias2, sx2,
                      sy2, z0, zx, zy, lanes[2 * n + i] / area, lanes[6 * n + i] / area, lanes[10 * n + i] / area)
            for k in numba.literal_unroll(range(24)):
                out[k, i] = values[k]

    rng = np.random.default_rng(7)
    width, height, sub = 37, 29, raster.SUBPIXEL
    checked = 0
    for trial in range(200):
        lanes = np.zeros(rc._LANE_FIELDS * n)
        corners = lanes[:12 * n].reshape(3, 4, n)          # corner, (X, Y, 1/w, z), lane
        scale = [2, 8, 40][trial % 3]
        centre = rng.integers(-3 * sub, 40 * sub, size=(2, 1))
        corners[:, :2] = centre + rng.integers(-scale * sub, scale * sub, size=(3, 2, n))
        corners[:, 2] = rng.uniform(0.1, 3.0, size=(3, n))
        corners[:, 3] = rng.uniform(-1.2, 1.2, size=(3, n))
        hard = rng.integers(0, 6, size=n)
        corners[1, :2, hard == 1] = corners[0, :2, hard == 1]                     # repeated corner
        corners[2, :2, hard == 2] = 2 * corners[1, :2, hard == 2] - corners[0, :2, hard == 2]   # collinear
        corners[1, 1, hard == 3] = corners[0, 1, hard == 3]                       # horizontal edge
        corners[2, 0, hard == 4] = corners[1, 0, hard == 4]                       # vertical edge
        corners[:, :2, hard == 5] = (np.floor(corners[:, :2, hard == 5] / sub) * sub + 4)  # between centres
        gy0 = int(rng.integers(0, height))
        gy1 = min(height - 1, gy0 + int(rng.integers(0, 16)))
        expected = np.zeros((24, n))
        one_at_a_time(lanes, width, height, gy0, gy1, expected)
        in_lanes(lanes, width, height, gy0, gy1)
        got = lanes[12 * n:].reshape(24, n)
        rows = expected[4] <= expected[5]                    # lanes the scan rasterizes
        assert np.array_equal(got[4] <= got[5], rows)
        assert np.array_equal(got[:, rows].view(np.uint64), expected[:, rows].view(np.uint64))
        checked += np.count_nonzero(rows)
    assert checked > 1000


# -- where numba cannot be used ----------------------------------------------

def test_falls_back_to_numpy_with_one_warning(monkeypatch):
    def cannot_compile(*args):
        raise RuntimeError("no compiler here")
    monkeypatch.setattr(raster, "_COMPILED", {})
    monkeypatch.setattr(fallback, "_WARNED", set())
    monkeypatch.setattr(raster, "_warm_up", cannot_compile)
    scene, w, h = scenes()["torus"]
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(w / h)
    with pytest.warns(RuntimeWarning, match=r'no compiler here.*backend="numpy"'):
        got = rasterize(geom, proj, w, h)
    assert_bitwise_equal(rasterize(geom, proj, w, h, backend="numpy"), got)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error")                  # once only
        rasterize(geom, proj, w, h, dtype=np.float64)


RUN_ONE_FRAME = """
import threading, warnings, numpy as np
warnings.simplefilter("always")
{prelude}
with warnings.catch_warnings(record=True) as caught:
    import clshade
    from clshade import shapes
    from clshade.geometry import eye_space_geometry
    from clshade.raster import rasterize
    scene = clshade.Scene([clshade.Object(shapes.torus())], [],       # 4608 vertices: the compiled
                          clshade.Camera.look_at((0, 1, 4), (0, 0, 0), (0, 1, 0)))   # vertex passes too
    geom = eye_space_geometry(scene)
    proj = scene.camera.projection_matrix(1.0)
    a = rasterize(geom, proj, 48, 48)
    b = rasterize(geom, proj, 48, 48)
    ref = rasterize(geom, proj, 48, 48, backend="numpy")
    for t in threading.enumerate():     # the vertex passes compile on threads of their own
        if t.name in ("clshade-compile", "clshade-raster-compile"):
            t.join(240)
    eye_space_geometry(scene)
same = all(np.array_equal(getattr(a, f), getattr(ref, f)) for f in ("face_id", "depth", "bary_planes", "position_planes"))
# every warning of clshade's in the process: one per cause, whichever compiled pass met it first
mine = [w for w in caught if str(w.message).startswith("clshade:")]
print("WARNINGS", len(mine), "|".join(str(w.message) for w in mine))
print("OTHER", len(caught) - len(mine))
print("SAME", same, a.covered.sum())
"""


def run_python(code: str, env: dict, cwd) -> str:
    result = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], env=env, cwd=cwd,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    return result.stdout


WHILE_COMPILING = """
import os, sys, time, numpy as np
import clshade
from clshade import shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize
scene = clshade.Scene([clshade.Object(shapes.torus())], [], clshade.Camera.look_at((0, 1, 4), (0, 0, 0), (0, 1, 0)))
geom = eye_space_geometry(scene)
proj = scene.camera.projection_matrix(1.0)
ref = rasterize(geom, proj, 48, 48, backend="numpy")
same = lambda gb: all(np.array_equal(getattr(gb, f), getattr(ref, f))
                      for f in ("face_id", "material_id", "depth", "bary_planes", "position_planes"))
made = [rasterize(geom, proj, 48, 48)]
t0 = time.perf_counter()
while made[-1].rasterizer != "numba" and time.perf_counter() - t0 < 240:
    time.sleep(0.05)
    made.append(rasterize(geom, proj, 48, 48))
print("FIRST", made[0].rasterizer, "LAST", made[-1].rasterizer, "SAME", all(same(gb) for gb in made))
"""


def test_frames_use_numpy_while_the_kernels_compile(tmp_path):
    # A fresh install (an empty numba cache): the first call does not wait for
    # the compilation (seconds) but rasterizes with numpy, the same G-buffer;
    # later calls use the compiled kernels once they are ready, and the
    # compilation fills the cache even where the program ends first.
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    out = run_python(WHILE_COMPILING, env, tmp_path)
    assert "FIRST numpy LAST numba SAME True" in out, out
    assert list((tmp_path / "cache").rglob("*.nbi")), "nothing cached"
    quick = WHILE_COMPILING.replace("made = [rasterize(geom, proj, 48, 48)]",
                                    "made = [rasterize(geom, proj, 48, 48)]; sys.exit(0)")
    cache = tmp_path / "cache2"
    run_python(quick, dict(os.environ, NUMBA_CACHE_DIR=str(cache)), tmp_path)
    assert list(cache.rglob("*.nbi")), "a program that ended during the compilation left no cache"


def test_falls_back_when_numba_cannot_be_imported(tmp_path):
    out = run_python(RUN_ONE_FRAME.format(prelude="import sys; sys.modules['numba'] = None"),
                     dict(os.environ), tmp_path)
    assert "WARNINGS 1 " in out and "cannot be used (ModuleNotFoundError" in out and "numba" in out, out
    assert "SAME True" in out


def copy_of_the_package(tmp_path) -> Path:
    """The package copied to tmp_path/site, with a file where its __pycache__
    would go (numba cannot cache beside the modules, even as root)."""
    site = tmp_path / "site"
    shutil.copytree(Path(clshade.__file__).parent, site / "clshade", ignore=shutil.ignore_patterns("__pycache__"))
    kernels = Path(clshade.__file__).parent.parent / "kernels"
    if kernels.is_dir() and not (site / "clshade" / "kernels").exists():
        shutil.copytree(kernels, site / "kernels")
    (site / "clshade" / "__pycache__").write_text("")
    return site


def test_falls_back_when_numba_has_nowhere_to_cache(tmp_path):
    site = copy_of_the_package(tmp_path)
    (tmp_path / "home").write_text("")              # HOME a file: no user-wide cache either
    env = {k: val for k, val in os.environ.items() if not k.startswith("NUMBA_") and k != "XDG_CACHE_HOME"}
    env.update(HOME=str(tmp_path / "home"), PYTHONPATH=str(site))
    out = run_python(RUN_ONE_FRAME.format(prelude=""), env, tmp_path)
    assert "WARNINGS 1 " in out and "cannot cache" in out and ("using numpy" in out or 'backend="numpy"' in out), out
    assert "SAME True" in out


def test_read_only_install_caches_in_the_user_directory(tmp_path):
    # The package copied to a read-only folder (no __pycache__ can be written
    # beside the modules), HOME a fresh folder: numba caches under HOME, and a
    # second process loads from there (no warning, the same G-buffer).
    site = copy_of_the_package(tmp_path)        # and read-only below (root ignores the modes)
    home = tmp_path / "home"
    home.mkdir()
    for path in [site, *site.rglob("*")]:
        path.chmod(path.stat().st_mode & ~0o222)
    try:
        env = {k: val for k, val in os.environ.items() if not k.startswith("NUMBA_") and k != "XDG_CACHE_HOME"}
        env.update(HOME=str(home), PYTHONPATH=str(site))
        for _ in range(2):
            out = run_python(RUN_ONE_FRAME.format(prelude=""), env, tmp_path)
            assert "WARNINGS 0 " in out and "OTHER 0" in out and "SAME True" in out, out
        cached = list((home / ".cache").rglob("*.nbi"))
        assert cached, "numba wrote no cache index under HOME"
        assert not list(site.rglob("*.nbi")) and (site / "clshade" / "__pycache__").is_file()
    finally:
        for path in [site, *site.rglob("*")]:
            path.chmod(path.stat().st_mode | 0o200)


def test_material_plane_left_to_its_first_use_is_the_plane_made_at_once():
    """rasterize(material_ids=False): the compiled backend does not write the
    material_id plane; GBuffer.material_id then makes it from face ids, bit
    for bit the plane rasterize writes (two objects, so two materials)."""
    import clshade
    from clshade import raster, shapes
    from clshade.geometry import eye_space_geometry
    scene = clshade.Scene([clshade.Object(shapes.sphere(0.6, 32, 16), model=clshade.transforms.translation((-0.5, 0, 0))),
                           clshade.Object(shapes.sphere(0.6, 32, 16), model=clshade.transforms.translation((0.5, 0, 0)))],
                          [clshade.PointLight((1, 2, 3))], clshade.Camera.look_at((0, 0, 3), (0, 0, 0), (0, 1, 0)))
    geometry = eye_space_geometry(scene)
    projection = scene.camera.projection_matrix(96 / 64)
    made = raster.rasterize(geometry, projection, 96, 64, attributes=False)
    later = raster.rasterize(geometry, projection, 96, 64, attributes=False, material_ids=False)
    assert later.rasterizer == "numba"
    assert later._material_id is None                     # not written by the raster
    assert np.array_equal(later.material_id, made.material_id)
    assert set(np.unique(made.material_id)) == {-1, 0, 1}
    assert np.array_equal(later.face_id, made.face_id)


def test_frames_after_the_warm_up_compile_nothing_more():
    # numba compiles a function once per argument type, and a read-only array is a
    # type of its own: a one-object scene's face materials are read-only, a
    # concatenated scene's and the warm-up's are not.  Every frame passes them one
    # way, so the warm-up's compilation serves them all (passed as they came, the
    # first frame after the warm-up compiled scan_bands again, about 5 s)
    from clshade import raster_compiled
    one = simple_scene(mesh=shapes.sphere(1.0, 16, 8))
    two = clshade.Scene([clshade.Object(shapes.sphere(1.0, 16, 8)),
                         clshade.Object(shapes.cube(1.0), model=translation((2, 0, 0)))],
                        one.lights, one.camera)
    made = []
    for scene in (one, two):
        geom = eye_space_geometry(scene)
        assert geom.face_material.flags.writeable == (scene is two)
        made.append(rasterize(geom, scene.camera.projection_matrix(1.0), 40, 40))
    raster._warm_up(raster_compiled, np.float32, False)
    assert [gb.rasterizer for gb in made] == ["numba", "numba"]
    bary = list(inspect.signature(raster_compiled.scan_bands.py_func).parameters).index("bary")
    float32_planes = [sig for sig in raster_compiled.scan_bands.signatures if "float32, 3d" in str(sig[bary])]
    assert len(float32_planes) == 1, float32_planes


class _ArraysHoldingGarbage:
    """An array pool (rasterize's `arrays`) whose arrays hold what a reused
    array may hold: NaN in float arrays, 7 in integer ones."""

    def empty(self, shape, dtype):
        a = np.empty(shape, dtype)
        a.fill(np.nan if np.issubdtype(np.dtype(dtype), np.floating) else 7)
        return a


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_barycentric_planes_left_unwritten_where_empty_read_as_zeros(backend):
    """Both back ends write the barycentric planes where covered only (and
    between a row's covered pixels): on arrays that held garbage, the planes
    as the kernels get them (bary_planes_where_covered) still hold it at
    empty pixels outside the covered spans, and bary_planes, the planes every
    other reader gets, has zeros at every empty pixel and the values of a
    G-buffer made on fresh arrays elsewhere."""
    scene = simple_scene(mesh=shapes.torus(1.0, 0.4, 24, 12))
    geometry = eye_space_geometry(scene)
    projection = scene.camera.projection_matrix(80 / 60)
    fresh = rasterize(geometry, projection, 80, 60, attributes=False, backend="numpy")
    gb = rasterize(geometry, projection, 80, 60, attributes=False, backend=backend,
                   arrays=_ArraysHoldingGarbage())
    assert gb.rasterizer == backend
    empty = gb.face_id < 0
    assert empty.any() and (~empty).any()
    raw = gb.bary_planes_where_covered
    assert np.isnan(raw[:, empty]).any()                   # left as they were
    assert np.isfinite(raw[:, ~empty]).all()
    planes = gb.bary_planes
    assert planes is raw                                   # zeroed in place, once
    assert np.all(planes[:, empty] == 0)
    assert np.array_equal(planes, fresh.bary_planes)
    assert np.array_equal(gb.face_id, fresh.face_id)


def test_a_frame_on_reused_arrays_holding_garbage_is_the_fresh_frame():
    """A Phong frame whose G-buffer arrays come back from the renderer's pool
    holding NaN where the pixels are now empty (shade_barycentrics reads them
    in work-items with covered pixels too, and must replace them): the same
    image, bit for bit, as on fresh arrays, and finite."""
    scene = simple_scene(mesh=shapes.torus(1.0, 0.4, 48, 24))
    renderer = clshade.Renderer()
    reference = renderer.render(scene, 160, 120).color.copy()
    frame = renderer.render(scene, 160, 120)
    raw = frame.gbuffer.bary_planes_where_covered
    raw[:, frame.gbuffer.face_id < 0] = np.nan              # what a reused array might hold there
    address = raw.__array_interface__["data"][0]
    del frame, raw
    again = renderer.render(scene, 160, 120)
    reused = again.gbuffer.bary_planes_where_covered
    assert reused.__array_interface__["data"][0] == address   # the pool handed the array back
    assert np.isnan(reused[:, again.gbuffer.face_id < 0]).any()
    assert np.isfinite(again.color).all()
    assert np.array_equal(again.color, reference)
