"""Supersampling: render(..., samples=N) on an ordered grid, resolved by a
box filter on the device (clshade.antialias, kernels/resolve.cl)."""
from __future__ import annotations

import numpy as np
import pytest

import clshade
from clshade import antialias
from clshade.demo import demo_scene


@pytest.fixture(scope="module")
def scene():
    return demo_scene()


def reference_64(renderer, scene, w, h, shading="phong"):
    """The 64-sample reference (an 8x8 ordered grid, box-filtered on the host)
    and its edge pixels."""
    big = renderer.render(scene, 8 * w, 8 * h, shading=shading)
    return antialias.box_resolve(np.clip(big.color, 0, 1), 8), antialias.edge_pixels(big.gbuffer, 8)


@pytest.mark.parametrize("bad", [0, 2, 3, 8, 64, 4.0, "4", True, None])
def test_bad_sample_counts_are_refused_by_name(renderer, scene, bad):
    with pytest.raises(clshade.ValidationError, match=r"samples: expected one of 1, 4, 9, 16"):
        renderer.render(scene, 8, 6, samples=bad)


def test_a_sample_grid_over_the_raster_limit_is_refused(renderer, scene):
    with pytest.raises(clshade.ValidationError, match=r"samples: 16 samples per pixel make a 16388x32"):
        renderer.render(scene, 4097, 8, samples=16)


@pytest.mark.parametrize("shading", clshade.SHADINGS)
@pytest.mark.parametrize("samples", [4, 9])
def test_the_resolve_is_the_box_filter_of_the_larger_frame(renderer, scene, shading, samples):
    k = int(round(samples ** 0.5))
    frame = renderer.render(scene, 40, 30, shading=shading, samples=samples)
    big = renderer.render(scene, 40 * k, 30 * k, shading=shading)
    assert frame.color.shape == (30, 40, 4) and frame.color.dtype == np.float32
    assert frame.samples == samples
    assert frame.gbuffer.face_id.shape == (30 * k, 40 * k)       # the sample-resolution G-buffer
    np.testing.assert_allclose(frame.color, antialias.box_resolve(big.color, k), atol=2e-6)
    assert frame.timings["resolve"] > 0


def test_one_sample_is_the_plain_frame(renderer, scene):
    a = renderer.render(scene, 40, 30)
    b = renderer.render(scene, 40, 30, samples=1)
    assert np.array_equal(a.color, b.color) and b.timings["resolve"] == 0
    assert "antialiasing: off" in b.plan.explain()


def test_the_plan_explains_the_samples_and_their_memory(renderer, scene):
    text = renderer.render(scene, 40, 30, samples=4).plan.explain()
    assert "antialiasing: on (4 samples per pixel, ordered 2x2 grid: G-buffer and shading at 80x60" in text
    assert "bytes per sample" in text
    assert renderer.plan(scene, 40, 30, samples=4).explain() == text
    with pytest.raises(clshade.ValidationError, match="samples"):
        renderer.plan(scene, 40, 30, samples=5)


def test_a_supersampled_gbuffer_relights_at_the_same_samples(renderer, scene):
    first = renderer.render(scene, 40, 30, samples=4)
    again = renderer.render(scene, 40, 30, samples=4, gbuffer=first.gbuffer)
    np.testing.assert_allclose(again.color, first.color, atol=1e-6)
    with pytest.raises(clshade.ValidationError, match="gbuffer: expected a 40x30"):
        renderer.render(scene, 40, 30, gbuffer=first.gbuffer)


def test_double_precision_resolves_in_double(renderer, scene):
    frame = renderer.render(scene, 20, 15, precision="double", samples=4)
    big = renderer.render(scene, 40, 30, precision="double")
    assert frame.color.dtype == np.float64
    np.testing.assert_allclose(frame.color, antialias.box_resolve(big.color, 2), atol=1e-12)


@pytest.mark.parametrize("shading", ["phong", "flat"])
def test_four_samples_halve_the_edge_error_against_64(renderer, scene, shading):
    w, h = 120, 90
    ref, edges = reference_64(renderer, scene, w, h, shading)
    assert edges.sum() > 200
    e1, e4, e16 = (antialias.edge_error(renderer.render(scene, w, h, shading=shading, samples=n).color, ref, edges)
                   for n in (1, 4, 16))
    assert e4 <= 0.5 * e1
    assert e16 < e4


SCENE_FILE = """
[image]
width = 32
height = 24
[render]
samples = {samples}
[camera]
eye = [0, 0, 4]
at = [0, 0, 0]
[[objects]]
mesh = "sphere"
[[lights]]
type = "point"
position = [2, 3, 4]
"""


def test_scene_files_take_samples(renderer):
    from clshade import scenefile
    sf = scenefile.loads(SCENE_FILE.format(samples=4))
    assert sf.samples == 4 and sf.render_kwargs()["samples"] == 4
    frame = sf.render(renderer)
    assert frame.samples == 4 and frame.gbuffer.face_id.shape == (48, 64)
    assert scenefile.loads(scenefile.dumps(sf)).samples == 4
    with pytest.raises(clshade.ValidationError, match=r"render.samples: expected one of 1, 4, 9, 16"):
        scenefile.loads(SCENE_FILE.format(samples=3))


def test_the_viewer_supersamples_its_full_frames(renderer, scene):
    from clshade import view
    viewer = view.Viewer(scene, renderer, window_size=(32, 24), off_screen=True, samples=4)
    viewer.show()
    assert viewer.last_frame.samples == 4
    with pytest.raises(clshade.ValidationError, match="samples"):
        view.Viewer(scene, renderer, off_screen=True, samples=2)
