"""Viewing that says so: no display raises; compare's titles fit scaled-down
panels; off-screen pixels show inline in Jupyter.  And a NaN mesh file's error."""
from __future__ import annotations

import numpy as np
import pytest

import clshade
from clshade import shapes, view


@pytest.fixture
def headless(monkeypatch):
    import pyvista as pv
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(pv, "OFF_SCREEN", False)
    monkeypatch.setattr("sys.platform", "linux")


@pytest.fixture(scope="module")
def scene():
    return view.default_scene(shapes.sphere(theta=12, phi=6))


def test_windows_without_a_display_raise_and_say_what_to_do(headless, scene, renderer):
    image = np.zeros((8, 8, 3))
    calls = [lambda: view.show(image), lambda: view.compare([image, image]),
             lambda: view.show_gouraud(scene, renderer=renderer), lambda: view.Viewer(scene, renderer)]
    for call in calls:
        with pytest.raises(view.NoDisplayError, match=r"no display.*--screenshot PATH.*off_screen=True"):
            call()
    assert view.show(image, off_screen=True).shape == (8, 8, 3)     # off screen still works


@pytest.mark.parametrize("w, h", [(400, 300), (800, 600), (1280, 720)])
def test_compare_titles_are_whole_when_panels_are_scaled_down(w, h):
    panels = [np.zeros((h, w, 3), np.uint8)] * 5                     # black: only the titles are white
    img = np.asarray(view.compare(panels, ["flat", "gouraud", "phong", "toon", "error: gouraud - phong"],
                                  off_screen=True))
    white_rows = np.nonzero((img.min(axis=-1) > 200).any(axis=1))[0]
    assert white_rows.size > 5                                       # the titles are drawn
    assert white_rows.min() >= 2                                     # and not cut off at the top


def test_off_screen_pixels_show_inline(scene, renderer):
    pixels = view.show(renderer.render(scene, 24, 16), off_screen=True)
    assert isinstance(pixels, np.ndarray) and pixels.shape == (16, 24, 3) and pixels.dtype == np.uint8
    png = pixels._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    from PIL import Image
    import io
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png))), pixels)
    shot = view.compare([pixels, pixels], off_screen=True)
    assert hasattr(shot, "_repr_png_")


def test_a_nan_mesh_file_is_not_called_an_invalid_file(tmp_path):
    path = tmp_path / "nan.ply"
    path.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                    "property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                    "0 0 0\n1 nan 0\n0 1 0\n3 0 1 2\n")
    with pytest.raises(clshade.ValidationError, match="finite") as exc:
        clshade.Mesh.read(path)
    assert "valid PLY" not in str(exc.value)
