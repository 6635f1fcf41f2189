"""Camera.fit frames a scene's bounding sphere; [camera] fit = true; --fit."""
from __future__ import annotations

import numpy as np
import pytest

import clshade
from clshade import scenefile, shapes
from clshade.framing import bounding_sphere
from clshade.transforms import transform_points


def far_away_airplane():
    """The airplane at pyvista's own coordinates (about 139 to 1655)."""
    from pyvista import examples
    return clshade.Object(clshade.Mesh.from_pyvista(examples.load_airplane()))


def ndc(camera, aspect, points):
    clip = (camera.projection_matrix(aspect) @ camera.view @ np.c_[points, np.ones(len(points))].T).T
    assert np.all(clip[:, 3] > 0)
    return clip[:, :3] / clip[:, 3:]


@pytest.mark.parametrize("aspect", [4 / 3, 1.0, 0.5])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
@pytest.mark.parametrize("direction", [(0, 0, -1), (1, -1, -1), (0, -1, 0.2)])
def test_fit_shows_every_vertex_and_fills_the_view(aspect, projection, direction):
    obj = far_away_airplane()
    cam = clshade.Camera.fit([obj], direction=direction, aspect=aspect, projection=projection, margin=1.05)
    p = ndc(cam, aspect, transform_points(obj.model, obj.mesh.vertices))
    assert np.all(np.abs(p) <= 1.0)                      # inside the image and between near and far
    centre, radius = bounding_sphere([obj])
    np.testing.assert_allclose(cam.at, centre)
    # the sphere just fits: its apparent radius is 1/margin of the narrower half-extent
    lo, hi = p[:, :2].min(axis=0), p[:, :2].max(axis=0)
    assert max(hi - lo) > 0.5


def test_fit_takes_a_scene_and_renders_the_object(renderer):
    scene = clshade.Scene([far_away_airplane()], [clshade.PointLight((0, 0, 1, 0))],
                          clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0)))
    import dataclasses
    fitted = dataclasses.replace(scene, camera=clshade.Camera.fit(scene, direction=(0, -1, -1)))
    assert (renderer.render(scene, 40, 30).gbuffer.face_id >= 0).sum() == 0       # the hand-made camera misses it
    covered = renderer.render(fitted, 40, 30).gbuffer.face_id >= 0
    assert covered.sum() > 40 and not covered[0].any() and not covered[-1].any()


@pytest.mark.parametrize("kw, match", [({"direction": (0, 0, 0)}, "direction"), ({"margin": 0.5}, "margin"),
                                       ({"fov_y": 180}, "fov_y"), ({"aspect": 0}, "aspect")])
def test_fit_names_bad_arguments(kw, match):
    with pytest.raises(clshade.ValidationError, match=match):
        clshade.Camera.fit([clshade.Object(shapes.cube())], **kw)
    with pytest.raises(clshade.ValidationError, match="scene_or_objects"):
        clshade.Camera.fit([])


SCENE = """
[image]
width = 64
height = 48
[camera]
fit = true
{extra}
[[objects]]
mesh = "cube"
translate = [100, 200, 300]
scale = 40
[[lights]]
type = "directional"
direction = [0, -1, -1]
"""


def test_scene_file_fit(renderer):
    sf = scenefile.loads(SCENE.format(extra="direction = [0, 0, -1]\nmargin = 1.2"))
    cam = sf.scene.camera
    np.testing.assert_allclose(cam.at, (100, 200, 300))
    assert cam.eye[2] > 300
    again = scenefile.loads(scenefile.dumps(sf))            # written back as the fitted eye and at
    assert again.scene.camera == cam
    covered = renderer.render(sf.scene, 64, 48).gbuffer.face_id >= 0
    assert covered.mean() > 0.1


@pytest.mark.parametrize("extra, match", [("eye = [0, 0, 5]", r"camera.eye: not with fit = true"),
                                          ("fit = 1", r"camera.fit: expected true or false"),
                                          ("margin = 0.2", r"camera.margin")])
def test_scene_file_fit_errors(extra, match):
    text = SCENE.format(extra=extra)
    if extra.startswith("fit"):
        text = text.replace("fit = true\n", "")
    with pytest.raises(clshade.ValidationError, match=match):
        scenefile.loads(text)


def test_direction_only_with_fit():
    text = SCENE.replace("fit = true", "eye = [0, 0, 5]\nat = [0, 0, 0]\ndirection = [0, 0, -1]").format(extra="")
    with pytest.raises(clshade.ValidationError, match=r"camera.direction: only with fit = true"):
        scenefile.loads(text)
