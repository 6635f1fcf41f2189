"""pyvista views, off screen: what the window shows is compared with the clshade frame."""
from __future__ import annotations

import numpy as np
import pytest

import clshade
from clshade import view

from conftest import simple_scene

W, H = 64, 48


@pytest.fixture(scope="module")
def scene():
    return simple_scene(background=(0.2, 0.3, 0.4, 1.0))


@pytest.fixture(scope="module")
def frames(renderer, scene):
    return {mode: renderer.render(scene, W, H, shading=mode) for mode in clshade.SHADINGS}


def _rgb(frame):
    return frame.to_uint8()[..., :3].astype(int)


def test_show_draws_the_frame_pixel_for_pixel(frames, tmp_path):
    shot = tmp_path / "show.png"
    img = view.show(frames["phong"], screenshot=shot)      # a screenshot path: no window, a PNG
    assert img.shape == (H, W, 3) and img.dtype == np.uint8
    assert np.abs(img.astype(int) - _rgb(frames["phong"])).mean() < 1.0
    from PIL import Image
    assert Image.open(shot).size == (W, H)


def test_compare_puts_the_panels_side_by_side(frames):
    panels = list(frames.values()) + [view.error_map(frames["gouraud"], frames["phong"])]
    img = view.compare(panels, list(frames) + ["error: gouraud - phong"], off_screen=True)
    assert img.shape == (H, 5 * W, 3)
    body = slice(H // 3, H)                                  # below the titles
    for i, frame in enumerate(frames.values()):
        panel = img[body, i * W:(i + 1) * W].astype(int)
        diff = np.abs(panel - _rgb(frame)[body])
        assert np.median(diff) == 0 and diff.mean() < 4.0, frame.shading
    # the error map panel is colour-mapped: dark where Gouraud and Phong agree (the background)
    err = img[body, 4 * W:5 * W - W // 5]
    background = frames["phong"].gbuffer.face_id[body][:, :err.shape[1]] < 0
    assert err[background].mean() < 30
    with pytest.raises(clshade.ValidationError, match="titles"):
        view.compare(list(frames.values()), ["one"], off_screen=True)
    with pytest.raises(clshade.ValidationError, match="frames"):
        view.compare([], off_screen=True)
    with pytest.raises(clshade.ValidationError, match=r"frames\[1\]"):
        view.compare([frames["flat"], np.zeros((4, 4, 7))], off_screen=True)


def test_error_map():
    a = np.zeros((2, 3, 4), np.float32)
    b = a.copy()
    b[1, 2, 1] = 0.25
    b[0, 0, 3] = 1.0                                         # alpha does not count
    e = view.error_map(a, b)
    assert e.shape == (2, 3) and e.dtype == np.float32
    assert e[1, 2] == 0.25 and e.sum() == 0.25
    with pytest.raises(clshade.ValidationError, match="a, b"):
        view.error_map(a, np.zeros((3, 3, 4)))


def test_show_gouraud_matches_the_gouraud_frame(renderer, scene, frames):
    img = view.show_gouraud(scene, renderer=renderer, window_size=(W, H), off_screen=True)
    ref = _rgb(frames["gouraud"])
    covered = frames["gouraud"].gbuffer.face_id >= 0
    background = ref[~covered][0]                            # encoded as the frame encodes it
    drawn = np.any(np.abs(img.astype(int) - background) > 3, axis=-1)
    assert (covered & drawn).sum() / (covered | drawn).sum() > 0.9
    assert np.abs(img.astype(int) - ref)[covered & drawn].mean() < 12
    colors = view.vertex_colors(scene, renderer)
    assert colors[0].shape == (scene.objects[0].mesh.n_vertices, 4) and colors[0].dtype == np.float32


def test_show_gouraud_of_a_bare_mesh(renderer):
    mesh = clshade.shapes.torus(u=24, v=12)
    img = view.show_gouraud(mesh, renderer=renderer, window_size=(W, H), off_screen=True)
    assert img.shape == (H, W, 3) and img.std() > 5         # something lit is in view
    with pytest.raises(clshade.ValidationError, match="mesh"):
        view.show_gouraud("torus", off_screen=True)


def test_viewer_re_renders_on_camera_moves(renderer, scene, frames):
    viewer = view.Viewer(scene, renderer, window_size=(W, H), off_screen=True)
    try:
        first = viewer.screenshot()
        assert viewer.frames == 1
        assert np.abs(first.astype(int) - _rgb(frames["phong"])).mean() < 1.0
        viewer.plotter.camera.Azimuth(40)                    # any camera change re-renders
        moved = viewer.screenshot()
        assert viewer.frames == 2
        assert np.abs(moved.astype(int) - first).mean() > 2
        np.testing.assert_allclose(viewer.camera().eye, viewer.plotter.camera.position)
        again = renderer.render(clshade.Scene(scene.objects, scene.lights, viewer.camera(), scene.background),
                                W, H)
        assert np.abs(moved.astype(int) - _rgb(again)).mean() < 1.0
        viewer.screenshot()
        assert viewer.frames == 2                            # no camera change, no new clshade frame
        # a mouse drag through the interactor: reduced resolution while dragging, full after
        iren = viewer.plotter.iren.interactor
        iren.SetEventInformation(W // 2, H // 2)
        iren.InvokeEvent("LeftButtonPressEvent")
        iren.SetEventInformation(W // 2 + 10, H // 2)
        iren.InvokeEvent("MouseMoveEvent")
        assert viewer.last_frame.color.shape[:2] == (H // 2, W // 2)
        iren.InvokeEvent("LeftButtonReleaseEvent")
        assert viewer.last_frame.color.shape[:2] == (H, W) and viewer.frames >= 4
    finally:
        viewer.close()


def test_view_and_bad_input(renderer, scene, tmp_path):
    img = view.view(scene, renderer, window_size=(W, H), screenshot=tmp_path / "v.png", shading="toon")
    assert img.shape == (H, W, 3) and (tmp_path / "v.png").is_file()
    with pytest.raises(clshade.ValidationError, match="shading"):
        view.Viewer(scene, renderer, shading="wire", off_screen=True)
    with pytest.raises(clshade.ValidationError, match="scene"):
        view.Viewer("scene.toml", renderer, off_screen=True)
    with pytest.raises(clshade.ValidationError, match="window_size"):
        view.show(np.zeros((4, 4, 3)), window_size=(0, 3), off_screen=True)


def test_viewer_re_renders_at_a_new_window_size(renderer, scene):
    viewer = view.Viewer(scene, renderer, window_size=(W, H), off_screen=True)
    try:
        viewer.screenshot()
        viewer.plotter.window_size = (2 * W, H)
        img = viewer.screenshot()
        assert img.shape == (H, 2 * W, 3)
        assert viewer.last_frame.color.shape[:2] == (H, 2 * W)
    finally:
        viewer.close()


def test_error_map_refuses_what_is_not_a_finite_image():
    import clshade
    from clshade import view
    good = np.zeros((4, 5, 4))
    for bad in ("x", np.full((4, 5, 4), np.nan), [[1, 2], [3]]):
        with pytest.raises(clshade.ValidationError, match="^a: "):
            view.error_map(bad, good)
        with pytest.raises(clshade.ValidationError, match="^b: "):
            view.error_map(good, bad)
    assert view.error_map(good, good + 0.5).tolist() == np.full((4, 5), 0.5, np.float32).tolist()
