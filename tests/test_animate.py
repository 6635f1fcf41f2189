"""clshade.animate: orbit cameras, sweep parameters, the MP4/GIF writer and
the animate and sweep subcommands."""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

import clshade
from clshade import animate, batch, scenefile
from clshade.errors import ValidationError

DEMO = Path(__file__).resolve().parents[1] / "scenes" / "demo.toml"


@pytest.fixture(scope="module")
def demo():
    return scenefile.load(DEMO)


# -- orbit -------------------------------------------------------------------------
def test_orbit_turns_the_eye_about_the_target(demo):
    cam = demo.scene.camera
    cams = animate.orbit_cameras(cam, 8)
    at = np.array(cam.at)
    r0 = np.linalg.norm(np.array(cam.eye) - at)
    assert cams[0].eye == pytest.approx(cam.eye)
    for i, c in enumerate(cams):
        off = np.array(c.eye) - at
        assert c.at == pytest.approx(cam.at)
        assert np.linalg.norm(off) == pytest.approx(r0)
        assert off[1] == pytest.approx(cam.eye[1] - at[1])           # height along the axis kept
        angle = math.degrees(math.atan2(off[0], off[2]))            # the demo's eye starts on +z
        assert (angle - 45 * i + 180) % 360 - 180 == pytest.approx(0, abs=1e-9)


def test_orbit_elevation_and_axis(demo):
    cam = demo.scene.camera
    cams = animate.orbit_cameras(cam, 4, elevation=30.0)
    at = np.array(cam.at)
    r0 = np.linalg.norm(np.array(cam.eye) - at)
    for c in cams:
        off = np.array(c.eye) - at
        assert math.degrees(math.asin(off[1] / r0)) == pytest.approx(30.0)
    x = animate.orbit_cameras(cam, 4, axis=(1, 0, 0), degrees=90)
    assert np.array(x[2].eye)[0] == pytest.approx(cam.eye[0])         # turning about x keeps x


def test_orbit_center_bounds(demo):
    c = animate.bounds_center(demo.scene)
    jobs = animate.orbit(DEMO, 3, center="bounds")
    assert all(j.camera.at == pytest.approx(tuple(c)) for j in jobs)
    assert jobs[0].scene == str(DEMO)              # a path stays a path: small jobs
    jobs = animate.orbit(DEMO, 2, center=(0, 0, 0), output="out/dir")
    assert [Path(j.output).name for j in jobs] == ["frame_0000.png", "frame_0001.png"]


@pytest.mark.parametrize("kwargs, match", [
    ({"frames": 0}, "frames: expected a whole number >= 1"),
    ({"frames": 2, "elevation": 90}, r"elevation: expected degrees in \(-90, 90\)"),
    ({"frames": 2, "axis": (0, 0, 0)}, "axis: expected a non-zero vector"),
    ({"frames": 2, "axis": (0, 1)}, "axis: expected 3 finite numbers"),
    ({"frames": 2, "center": "middle"}, "center: expected 'camera', 'bounds' or 3 numbers"),
    ({"frames": 2, "output": "f_{}_{}.png"}, "output: expected a pattern with one {} field"),
    ({"frames": 2, "output": "f.png{0:.0}"}, "output"),
    ({"frames": 11, "output": "f_{!s:.1}.png"}, "output: the pattern .* gives frames 1 and 10 the same name"),
])
def test_orbit_bad_input(kwargs, match):
    frames = kwargs.pop("frames")
    with pytest.raises(ValidationError, match=match):
        animate.orbit(DEMO, frames, **kwargs)


def test_orbit_up_along_the_view_is_named(demo):
    cam = clshade.Camera.look_at((0, 0, 5), (0, 0, 0), (0, 1, 0))
    with pytest.raises(ValidationError, match="axis, elevation"):
        animate.orbit_cameras(cam, 4, axis=(1, 0, 0))        # frame 1 looks straight down the up vector


# -- sweep -------------------------------------------------------------------------
def test_sweep_material_of_every_object_using_it(demo):
    jobs = animate.sweep(DEMO, "materials.gold.shininess", [1, 1000])
    scene, _, _, _ = batch.resolve(jobs[1])
    gold = dict(demo.material_names)["gold"]
    users = [i for i, o in enumerate(demo.scene.objects) if o.material is gold]
    assert users
    for i, o in enumerate(scene.objects):
        if i in users:
            assert o.material.shininess == 1000 and o.material.diffuse == gold.diffuse
        else:
            assert o.material == demo.scene.objects[i].material


def test_sweep_lights_objects_camera_render(demo):
    s, _, _, kw = batch.resolve(animate.sweep(DEMO, "lights[0].diffuse", [(0.5, 0.5, 0.5)])[0])
    assert s.lights[0].diffuse == (0.5, 0.5, 0.5, 1.0) and s.lights[1:] == demo.scene.lights[1:]
    s, _, _, kw = batch.resolve(animate.sweep(DEMO, "objects[1].material.shininess", [7])[0])
    assert s.objects[1].material.shininess == 7
    s, _, _, kw = batch.resolve(animate.sweep(DEMO, "camera.fov_y", [30])[0])
    assert s.camera.fov_y == 30
    jobs = animate.sweep(DEMO, "render.shading", list(clshade.SHADINGS), settings={"precision": "double"})
    assert [batch.resolve(j)[3]["shading"] for j in jobs] == list(clshade.SHADINGS)
    assert batch.resolve(jobs[0])[3]["precision"] == "double"


@pytest.mark.parametrize("param, values, match", [
    ("materials.gld.shininess", [1], "materials.gld.shininess: no material named 'gld'"),
    ("materials.gold.shine", [1], "materials.gold.shininess|materials.gold.shine: expected a material field"),
    ("materials.gold.shininess", [-1], "materials.gold.shininess: shininess"),
    ("materials.gold.shininess", [], "values: expected at least one value for materials.gold.shininess"),
    ("materials.gold.shininess", 5, "values: expected a sequence"),
    ("lights[9].diffuse", [(1, 1, 1)], r"lights\[9\].diffuse: the scene has 2 lights"),
    ("lights[0].colour", [(1, 1, 1)], r"lights\[0\].colour: PointLight has no field 'colour'"),
    ("render.samples", [4, 3], "render.samples: samples: expected one of 1, 4, 9, 16"),
    ("render.samples", [True], "render.samples: samples: expected one of"),
    ("render.glossiness", [4], "render.glossiness: expected render.KEY .*no 'glossiness' setting"),
    ("render.shading", ["glossy"], "render.shading: shading"),
    ("objects[7].material.shininess", [1], r"objects\[7\].material.shininess: the scene has 4 objects"),
    ("gold.shininess", [1], "parameter: expected materials.NAME.FIELD"),
])
def test_sweep_bad_parameters_named(param, values, match):
    with pytest.raises(ValidationError, match=match):
        animate.sweep(DEMO, param, values)


# -- writers -------------------------------------------------------------------------
def _frames(n, w=32, h=24):
    for i in range(n):
        color = np.zeros((h, w, 4), np.float32)
        color[..., 0] = i / max(n - 1, 1)
        color[..., 3] = 1
        yield clshade.Frame(color=color, gbuffer=None, timings={}, shading="phong", specular="blinn",
                            precision="float")


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_write_video_frames_and_size(tmp_path, suffix):
    iio = pytest.importorskip("imageio.v2", reason="imageio is not installed (pip install 'clshade[animate]')")
    if suffix == ".mp4":
        pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed (clshade[animate])")
    path = animate.write_video(_frames(5), tmp_path / f"v{suffix}", fps=10)
    reader = iio.get_reader(path)
    got = [np.asarray(f) for f in reader]
    reader.close()
    assert len(got) == 5 and got[0].shape[:2] == (24, 32)
    # the red ramp survives encoding (within lossy-codec tolerance)
    assert got[0][..., 0].mean() < 20 and got[-1][..., 0].mean() > 235
    assert [p.name for p in tmp_path.iterdir()] == [f"v{suffix}"]        # no temporary left behind


def test_write_video_refuses_links_and_writes_as_every_output(tmp_path):
    """A video is written as clshade.atomicio writes every file: a link at the
    name (to a file, dangling, to a folder) is refused before any frame is
    encoded, a new file gets the umask's permissions and an old one keeps its own."""
    pytest.importorskip("imageio.v2", reason="imageio is not installed (pip install 'clshade[animate]')")
    import os
    target = tmp_path / "precious.txt"
    target.write_text("keep")
    (tmp_path / "folder").mkdir()
    for name, points_to in (("to_file.gif", target), ("dangling.gif", tmp_path / "nowhere.gif"),
                            ("to_folder.gif", tmp_path / "folder")):
        (tmp_path / name).symlink_to(points_to)
        encoded = []
        with pytest.raises(ValidationError, match="symbolic link"):
            animate.write_video((encoded.append(f) or f for f in _frames(2)), tmp_path / name)
        assert encoded == [] and (tmp_path / name).is_symlink()
    assert target.read_text() == "keep" and not (tmp_path / "nowhere.gif").exists()
    umask = os.umask(0o022)
    os.umask(umask)
    animate.write_video(_frames(2), tmp_path / "new.gif")
    assert (tmp_path / "new.gif").stat().st_mode & 0o777 == 0o666 & ~umask
    os.chmod(tmp_path / "new.gif", 0o640)
    animate.write_video(_frames(3), tmp_path / "new.gif")
    assert (tmp_path / "new.gif").stat().st_mode & 0o777 == 0o640
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling.gif", "folder", "new.gif", "precious.txt",
                                                         "to_file.gif", "to_folder.gif"]


def test_write_video_bad_input(tmp_path):
    with pytest.raises(ValidationError, match="path: expected a file ending in .mp4 or .gif"):
        animate.write_video(_frames(1), tmp_path / "v.avi")
    with pytest.raises(ValidationError, match="fps: expected"):
        animate.write_video(_frames(1), tmp_path / "v.gif", fps=0)
    pytest.importorskip("imageio_ffmpeg", reason="imageio-ffmpeg is not installed (clshade[animate])")
    with pytest.raises(ValidationError, match="width, height: an MP4 .*even"):
        animate.write_video(_frames(1, 33, 24), tmp_path / "v.mp4")
    with pytest.raises(ValidationError, match="frames: expected at least one frame"):
        animate.write_video(iter(()), tmp_path / "v.gif")
    assert list(tmp_path.iterdir()) == []


# -- the command line -------------------------------------------------------------------
def test_cli_param_values():
    from clshade.cli_batch import parse_param
    assert parse_param("materials.gold.shininess=1,10,100.5") == ("materials.gold.shininess", [1, 10, 100.5])
    assert parse_param("lights[0].diffuse=[1,0,0],[0,1,0]") == ("lights[0].diffuse", [[1, 0, 0], [0, 1, 0]])
    assert parse_param("render.shading=flat, toon") == ("render.shading", ["flat", "toon"])
    for bad in ("materials.gold.shininess", "=1,2", "x=1,,2", "x=1+"):
        with pytest.raises(ValidationError, match="--param"):
            parse_param(bad)


def test_cli_animate_and_sweep(tmp_path, capsys, renderer):
    pytest.importorskip("imageio.v2", reason="imageio is not installed (pip install 'clshade[animate]')")
    from clshade.cli import main
    gif = tmp_path / "turn.gif"
    assert main(["animate", str(DEMO), "-o", str(gif), "--frames", "3", "--orbit", "--size", "48x36",
                 "--workers", "1", "--no-progress", "--shading", "flat"]) == 0
    assert gif.is_file() and "3 frames" in capsys.readouterr().out
    out = tmp_path / "sweep"
    assert main(["sweep", str(DEMO), "--param", "materials.gold.shininess=1,1000", "-o", str(out),
                 "--size", "48x36", "--workers", "1", "--no-progress"]) == 0
    pngs = sorted(out.iterdir())
    assert [p.name for p in pngs] == ["materials.gold.shininess_000.png", "materials.gold.shininess_001.png"]
    from PIL import Image
    a, b = (np.asarray(Image.open(p)) for p in pngs)
    assert not np.array_equal(a, b)                                  # the highlight changed
    scene, w, h, kw = batch.resolve(animate.sweep(DEMO, "materials.gold.shininess", [1000], width=48, height=36)[0])
    assert np.array_equal(b, renderer.render(scene, w, h, **kw).to_uint8())      # bitwise as serial


def test_cli_bad_input_exit_2(tmp_path, capsys):
    from clshade.cli import main
    assert main(["sweep", str(DEMO), "--param", "materials.gld.shininess=1", "-o", str(tmp_path)]) == 2
    assert "materials.gld.shininess: no material named 'gld'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["animate", str(DEMO), "-o", str(tmp_path / "t.mp4"), "--workers", "0"])
    assert info.value.code == 2 and "--workers" in capsys.readouterr().err
    assert main(["animate", str(DEMO), "-o", str(tmp_path / "t.mp4"), "--workers", "2",
                 "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "give --workers" in capsys.readouterr().err


def test_animate_says_none_was_written_when_every_frame_failed(tmp_path, capsys):
    from clshade import cli
    (tmp_path / "file").write_text("")
    out = tmp_path / "file" / "frames"                  # below a file: no frame can be written
    assert cli.main(["animate", str(DEMO), "--frames", "2", "--size", "32x24", "--workers", "1", "--no-progress",
                     "-o", str(out)]) != 0
    err = capsys.readouterr().err
    assert "2 of 2 frames failed; none was written" in err, err
