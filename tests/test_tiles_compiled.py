"""The compiled per-tile light lists (clshade.tiles_compiled) give the numpy
code's lists (clshade.culling, backend="numpy") entry for entry: on
rasterized scenes with point and spot lights, and on random boxes and
spheres that touch tile edges."""
import numpy as np
import pytest

import clshade
from clshade import culling, packing, shapes
from clshade.geometry import eye_space_geometry
from clshade.raster import rasterize
from clshade.transforms import translation


def _lists(planes, covered, recs, cone_only=None):
    out = {}
    for backend in culling.BACKENDS:
        out[backend] = culling.tile_light_lists(planes, covered, recs, cone_only=cone_only, backend=backend)
    return out


def _assert_same(out):
    (tx_a, off_a, ids_a), (tx_b, off_b, ids_b) = out["numba"], out["numpy"]
    assert tx_a == tx_b
    np.testing.assert_array_equal(off_a, off_b)
    np.testing.assert_array_equal(ids_a, ids_b)
    assert ids_a.dtype == ids_b.dtype == np.int32


def _scene(n, seed):
    """A floor with boxes, n range-limited lights (a third of them spots, some
    without ambient, so that their cones cull too)."""
    rng = np.random.default_rng(seed)
    objs = [clshade.Object(shapes.plane(20.0, 8), clshade.Material())]
    objs += [clshade.Object(shapes.cube(1.2), clshade.Material(), translation((x, 0.6, z)))
             for x in (-4, 0, 4) for z in (-6, -2)]
    lights = []
    for k in range(n):
        pos = (rng.uniform(-10, 10), rng.uniform(0.2, 2.5), rng.uniform(-10, 4))
        ambient = (0, 0, 0) if k % 2 else (0.05, 0.05, 0.05)
        if k % 3 == 0:
            lights.append(clshade.SpotLight(pos, direction=tuple(rng.normal(size=3)), cutoff=rng.uniform(10, 80),
                                            ambient=ambient, range=rng.uniform(0.5, 4.0)))
        else:
            lights.append(clshade.PointLight(pos, ambient=ambient, range=rng.uniform(0.3, 4.0)))
    cam = clshade.Camera.look_at((0, 7, 9), (0, 0, -2), (0, 1, 0), fov_y=55)
    return clshade.Scene(objs, lights, cam)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("size", [(96, 72), (333, 250), (1280, 720)])
def test_compiled_lists_are_the_numpy_lists_on_rasterized_scenes(size, dtype):
    w, h = size
    for seed in (1, 2):
        scene = _scene(150, seed)
        gb = rasterize(eye_space_geometry(scene), scene.camera.projection_matrix(w / h), w, h, dtype=dtype)
        recs = packing.pack_lights(scene.lights, scene.camera.view)
        cone_only = [not any(light.ambient[:3]) for light in scene.lights]
        out = _lists(gb.position_planes, gb.covered, recs, cone_only)
        _assert_same(out)
        assert out["numba"][2].size > 0          # the scene's lights reach some tiles


def test_compiled_lists_are_the_numpy_lists_on_random_boxes_and_spheres():
    """Positions on a coarse grid (boxes share faces and corners with the
    spheres' extremes), spheres whose surfaces pass through box corners."""
    rng = np.random.default_rng(11)
    for trial in range(20):
        h, w = rng.integers(1, 90, size=2)
        planes = (rng.integers(-8, 9, size=(3, h, w)) * 0.25).astype(np.float32)
        covered = rng.random((h, w)) < rng.uniform(0.05, 1.0)
        n = int(rng.integers(0, 60))
        lights = [clshade.PointLight(tuple(rng.integers(-8, 9, size=3) * 0.25), range=float(rng.integers(1, 12) * 0.25))
                  for _ in range(n)]
        recs = packing.pack_lights(lights, np.eye(4)) if n else np.zeros((0, packing.LIGHT.stride))
        _assert_same(_lists(planes, covered, recs))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_boxes_from_barycentrics_are_the_boxes_of_the_position_planes(dtype):
    """culling.tile_boxes_interpolated, without the planes, against
    tile_boxes of the planes GBuffer.position_planes makes (both backends)."""
    for seed, (w, h) in ((1, (96, 72)), (2, (333, 250)), (3, (1280, 720))):
        scene = _scene(10, seed)
        geom = eye_space_geometry(scene)
        gb = rasterize(geom, scene.camera.projection_matrix(w / h), w, h, dtype=dtype, attributes=False)
        got = culling.tile_boxes_interpolated(gb.face_id, gb.bary_planes, geom.faces, geom.vertices)
        assert "position" in gb.pending              # no planes were made for it
        for backend in culling.BACKENDS:
            want = culling.tile_boxes(gb.position_planes, gb.covered, backend=backend)
            assert got[:2] == want[:2]
            for a, b in zip(got[2:], want[2:]):
                np.testing.assert_array_equal(a, b)


def test_an_unknown_backend_is_refused_by_name():
    with pytest.raises(clshade.ValidationError, match="backend"):
        culling.tile_boxes(np.zeros((3, 4, 4), np.float32), np.ones((4, 4), bool), backend="fortran")


def test_a_later_process_loads_the_compiled_passes_from_the_cache(tmp_path):
    # numba keys its cache on a function's code and the pickled contents of its
    # closure cells; a jitted helper in a cell pickles differently in every process,
    # so kernels closing over local helpers were compiled again (about 1.9 s) in
    # each process's first tiled frame.  A second process must only load them.
    import os
    import subprocess
    import sys
    import textwrap
    code = textwrap.dedent("""
        import numpy as np
        import clshade
        from clshade import culling, packing, rows_compiled
        assert rows_compiled.kernels() is not None
        covered = np.ones((20, 20), bool)
        recs = packing.pack_lights([clshade.PointLight((0.0, 0.0, -1.0), range=2.0)], np.eye(4))
        for real in (np.float32, np.float64):
            planes = np.zeros((3, 20, 20), real)
            planes[2] = -1.0
            boxes = culling.tile_boxes_interpolated(np.zeros((20, 20), np.int32), np.full((3, 20, 20), 1 / 3, real),
                                                    np.array([[0, 1, 2]], np.int32), -np.eye(3, dtype=real))
            for lists in (culling.tile_light_lists(planes, covered, recs),
                          culling.tile_light_lists(None, None, recs, boxes=boxes)):
                assert lists[2].size
        """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"), NUMBA_DEBUG_CACHE="1")
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
            for _ in range(2)]
    assert all(run.returncode == 0 for run in runs), runs[-1].stderr
    saved = [line for line in (runs[0].stdout + runs[0].stderr).splitlines() if "data saved" in line]
    assert any("tiles_compiled" in line for line in saved) and any("rows_compiled" in line for line in saved), \
        runs[0].stdout[-2000:] + runs[0].stderr[-2000:]
    again = [line for line in (runs[1].stdout + runs[1].stderr).splitlines() if "saved" in line]
    assert again == [], again
