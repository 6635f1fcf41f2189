"""Outlines (clshade.outline, kernels/outline.cl): on a cube over a plane, the
lines lie on the analytic silhouette and crease edges, projected here with
the test's own camera maths; none inside flat faces; widths 1 and 2; every
shading mode; frames without an outline unchanged."""
import numpy as np
import pytest

import clshade
from clshade import shapes
from clshade.errors import ValidationError
from clshade.transforms import translation

W, H = 96, 72
EYE, AT, UP, FOV = np.array([2.5, 2.2, 3.5]), np.array([0.0, 0.3, 0.0]), np.array([0.0, 1.0, 0.0]), 45.0
MAGENTA = (1.0, 0.0, 1.0, 1.0)       # no lit pixel of the scene is this colour


def cube_over_plane():
    cube = clshade.Object(shapes.cube(), clshade.Material(diffuse=(0.9, 0.5, 0.2), specular=(0, 0, 0)),
                          translation((0, 0.5, 0)))
    plane = clshade.Object(shapes.plane(4), clshade.Material(diffuse=(0.6, 0.7, 0.8), specular=(0, 0, 0)))
    return clshade.Scene([cube, plane], [clshade.PointLight((3, 4, 5))],
                         clshade.Camera.look_at(tuple(EYE), tuple(AT), tuple(UP), fov_y=FOV))


def project(points):
    """Pixel coordinates (x right, y down; pixel (i, j) has its centre at (i + 0.5, j + 0.5))
    of world points, by gluLookAt and gluPerspective written out here."""
    f = (AT - EYE) / np.linalg.norm(AT - EYE)
    s = np.cross(f, UP)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    rel = np.asarray(points, float) - EYE
    x, y, z = rel @ s, rel @ u, rel @ -f          # eye space, looking down -z
    t = 1 / np.tan(np.radians(FOV) / 2)
    ndc_x, ndc_y = t / (W / H) * x / -z, t * y / -z
    return np.stack([(ndc_x + 1) / 2 * W, (1 - ndc_y) / 2 * H], axis=1)


def expected_edges():
    """2D segments (K, 2, 2): the cube's edges with a face towards the eye
    (creases between two such faces, silhouettes otherwise: the convex cube
    hides none of them), then the plane's four sides (against the background)."""
    centre = np.array([0.0, 0.5, 0.0])
    corners = centre + np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    segments = []
    for i in range(8):
        for j in range(i + 1, 8):
            differ = np.flatnonzero(corners[i] != corners[j])
            if differ.size != 1:
                continue
            # the two faces at this edge: outward normals along the other axes
            normals = [np.sign(corners[i][o] - centre[o]) * np.eye(3)[o] for o in range(3) if o != differ[0]]
            if any((EYE - (centre + 0.5 * n)) @ n > 0 for n in normals):
                segments.append((corners[i], corners[j]))
    assert len(segments) == 9        # three faces seen: 3 creases, 6 silhouette edges
    for a, b in (((-2, -2), (2, -2)), ((2, -2), (2, 2)), ((2, 2), (-2, 2)), ((-2, 2), (-2, -2))):
        segments.append((np.array([a[0], 0, a[1]]), np.array([b[0], 0, b[1]])))
    return np.stack([project(np.array(seg)) for seg in segments])


def distance_to_segments(points, segments):
    """(P,) pixels from each point (P, 2) to the nearest segment (K, 2, 2)."""
    a, b = segments[:, 0], segments[:, 1]
    ab = b - a
    t = np.clip(np.einsum("pkj,kj->pk", points[:, None] - a, ab) / np.einsum("kj,kj->k", ab, ab), 0, 1)
    nearest = a + t[..., None] * ab
    return np.linalg.norm(points[:, None] - nearest, axis=2).min(axis=1)


@pytest.fixture(scope="module")
def frames(renderer):
    scene = cube_over_plane()
    out = {"plain": renderer.render(scene, W, H, shading="toon")}
    for width in (1, 2):
        out[width] = renderer.render(scene, W, H, shading="toon", outline={"width": width, "color": MAGENTA})
    return scene, out


def read_png(path):
    from PIL import Image
    return np.asarray(Image.open(path))


def outline_mask(frame):
    return np.all(frame.color == np.float32(MAGENTA), axis=-1)


@pytest.mark.parametrize("width", [1, 2])
def test_outline_pixels_lie_on_the_analytic_edges_and_cover_them(frames, width):
    _, f = frames
    mask = outline_mask(f[width])
    rows, cols = np.nonzero(mask)
    centres = np.stack([cols + 0.5, rows + 0.5], axis=1)
    edges = expected_edges()
    d = distance_to_segments(centres, edges)
    assert mask.sum() > 100
    # within `width` pixels of an edge (one pixel for width 1): none inside flat faces
    assert d.max() <= width + 0.05, centres[d > width + 0.05]
    # and every visible edge is drawn: points along the cube's edges have an outline pixel within a pixel
    for seg in edges[:-4]:
        for t in np.linspace(0.1, 0.9, 9):
            p = seg[0] + t * (seg[1] - seg[0])
            near = np.abs(centres - p).max(axis=1) <= 1.0 + 0.5 * width
            assert near.any(), (seg, t)


def test_width_two_is_twice_as_wide(frames):
    _, f = frames
    one, two = outline_mask(f[1]).sum(), outline_mask(f[2]).sum()
    assert 1.6 < two / one < 2.4
    assert np.all(outline_mask(f[2])[outline_mask(f[1])])          # the wider line holds the narrow one


def test_only_outline_pixels_change(frames):
    _, f = frames
    mask = outline_mask(f[1])
    np.testing.assert_array_equal(f[1].color[~mask], f["plain"].color[~mask])
    assert f["plain"].plan.defines == f[1].plan.defines            # the lighting variant is the same
    assert "outline: off" in f["plain"].plan.explain() and "outline: on" in f[1].plan.explain()


def test_every_mode_gets_the_same_lines(renderer, frames):
    scene, f = frames
    want = outline_mask(f[1])
    for shading in ("flat", "gouraud", "phong"):
        got = renderer.render(scene, W, H, shading=shading, outline={"color": MAGENTA})
        np.testing.assert_array_equal(outline_mask(got), want, err_msg=shading)


def test_silhouettes_or_creases_alone(renderer, frames):
    scene, f = frames
    both = outline_mask(f[1])
    sil = outline_mask(renderer.render(scene, W, H, shading="toon",
                                       outline={"crease": False, "color": MAGENTA}))
    crease = outline_mask(renderer.render(scene, W, H, shading="toon",
                                          outline={"silhouette": False, "color": MAGENTA}))
    assert sil.sum() > 0 and crease.sum() > 0
    np.testing.assert_array_equal(sil | crease, both)
    # creases lie inside the cube's silhouette: all on the cube (object 0)
    assert np.all(f[1].gbuffer.material_id[crease] == 0)


def test_a_frame_without_outline_builds_no_outline_kernel():
    renderer = clshade.Renderer()
    renderer.render(cube_over_plane(), W, H, shading="phong")
    assert all(source != "outline.cl" for source, _ in renderer.programs.variants())


@pytest.mark.parametrize("outline, message", [
    ("yes", "outline: expected None, True or a table"),
    ({"widht": 2}, "outline.widht: unknown key"),
    ({"width": 0}, r"outline.width: expected an integer number of pixels in \[1, 4\]"),
    ({"width": 1.5}, "outline.width"),
    ({"color": (1, 0)}, "outline.color"),
    ({"depth_threshold": 0}, "outline.depth_threshold: expected a value > 0"),
    ({"normal_threshold": 180}, r"outline.normal_threshold: expected degrees in \(0, 180\)"),
    ({"silhouette": False, "crease": False}, "nothing to draw"),
    ({"crease": 1}, "outline.crease: expected true or false"),
])
def test_bad_outlines_are_named_before_anything_runs(renderer, outline, message):
    before = renderer.programs.builds
    with pytest.raises(ValidationError, match=message):
        renderer.render(cube_over_plane(), W, H, outline=outline)
    assert renderer.programs.builds == before


SCENE_TOML = """
[image]
width = 96
height = 72
[render]
shading = "toon"
{outline}
[camera]
eye = [2.5, 2.2, 3.5]
at = [0, 0.3, 0]
[[objects]]
mesh = "cube"
translate = [0, 0.5, 0]
[[lights]]
type = "point"
position = [3, 4, 5]
"""


def test_scene_files_take_an_outline_and_write_it_back(renderer):
    from clshade import scenefile
    sf = scenefile.loads(SCENE_TOML.format(outline='outline = { width = 2, color = [1, 0, 1], crease = false }'))
    assert sf.outline == {"width": 2, "color": [1, 0, 1], "crease": False}
    frame = sf.render(renderer)
    assert "outline: on (silhouettes, 2 px" in frame.plan.explain()
    again = scenefile.loads(scenefile.dumps(sf))
    assert again.outline == sf.outline
    assert scenefile.loads(SCENE_TOML.format(outline="outline = false")).outline is None
    assert "outline" not in scenefile.loads(SCENE_TOML.format(outline="")).render_kwargs()
    with pytest.raises(ValidationError, match=r"render\.outline\.width: expected an integer"):
        scenefile.loads(SCENE_TOML.format(outline="outline = { width = 9 }"))
    with pytest.raises(ValidationError, match=r"render\.outline: expected true, false or a table"):
        scenefile.loads(SCENE_TOML.format(outline='outline = "thick"'))


def test_the_command_line_draws_outlines(tmp_path, capsys):
    from clshade import cli
    scene = tmp_path / "cube.toml"
    scene.write_text(SCENE_TOML.format(outline=""))
    assert cli.main(["render", str(scene), "-o", str(tmp_path / "plain.png")]) == 0
    assert cli.main(["render", str(scene), "-o", str(tmp_path / "lines.png"), "--outline", "--explain"]) == 0
    assert "outline: on" in capsys.readouterr().out
    assert cli.main(["render", str(scene), "-o", str(tmp_path / "wide.png"), "--outline", "2"]) == 0
    plain, lines, wide = (read_png(tmp_path / f"{n}.png") for n in ("plain", "lines", "wide"))
    black = [np.all(img[..., :3] == 0, axis=-1) & ~np.all(plain[..., :3] == 0, axis=-1) for img in (lines, wide)]
    assert 50 < black[0].sum() < black[1].sum()


def test_relit_double_and_orthographic_frames_get_their_lines(renderer, frames):
    scene, f = frames
    want = outline_mask(f[1])
    relit = renderer.render(scene, W, H, shading="toon", gbuffer=f["plain"].gbuffer, outline={"color": MAGENTA})
    np.testing.assert_array_equal(outline_mask(relit), want)
    double = renderer.render(scene, W, H, shading="gouraud", precision="double", outline={"color": MAGENTA})
    np.testing.assert_array_equal(np.all(double.color == MAGENTA, axis=-1), want)
    ortho = clshade.Scene(scene.objects, scene.lights,
                          clshade.Camera.orthographic(tuple(EYE), tuple(AT), tuple(UP), height=3.0))
    lines = renderer.render(ortho, W, H, shading="toon", outline={"color": MAGENTA, "silhouette": False})
    cube = lines.gbuffer.material_id == 0
    # the three crease edges of the cube, and nothing on the plane
    mask = outline_mask(lines)
    assert mask.sum() > 3 * 10 and np.all(cube[mask])
