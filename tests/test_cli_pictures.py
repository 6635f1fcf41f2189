"""The command line's pictures: formats by extension, encoding and exposure,
antialiasing, framing, toon bands, headless viewing, help and device errors."""
from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from clshade import cli
from clshade import imageio_formats as fmt

from test_cli import SCENE, run


@pytest.fixture
def scene_file(tmp_path):
    path = tmp_path / "scene.toml"
    path.write_text(SCENE)
    return path


def main(capsys, *args):
    code = cli.main([str(a) for a in args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("name, shape", [("a.jpg", (30, 40, 3)), ("a.jpeg", (30, 40, 3)), ("a.bmp", (30, 40, 3)),
                                         ("a.webp", (30, 40, 3)), ("a.tif", (30, 40, 4)), ("a.png", (30, 40, 4))])
def test_render_writes_what_the_extension_asks_for(scene_file, tmp_path, capsys, name, shape):
    out = tmp_path / "out" / name
    code, _, err = main(capsys, "render", scene_file, "-o", out, "--size", "40x30")
    assert code == 0, err
    assert np.asarray(Image.open(out)).shape == shape


def test_render_writes_linear_float_npy_and_16_bit_png(scene_file, tmp_path, capsys):
    assert main(capsys, "render", scene_file, "-o", tmp_path / "a.npy", "--size", "40x30")[0] == 0
    color = np.load(tmp_path / "a.npy")
    assert color.shape == (30, 40, 4) and color.dtype == np.float32
    np.testing.assert_allclose(color[0, 0], (0.1, 0.1, 0.2, 1.0), atol=1e-7)    # linear background
    assert main(capsys, "render", scene_file, "-o", tmp_path / "b.png", "--size", "40x30", "--bits", "16")[0] == 0
    assert (tmp_path / "b.png").read_bytes()[24] == 16                            # IHDR bit depth
    assert main(capsys, "render", scene_file, "-o", tmp_path / "c.exr", "--size", "40x30")[0] == 0


@pytest.mark.parametrize("name, message", [("out/a", "has no extension; expected one of .png"),
                                           ("a.gif", "unknown image format '.gif'")])
def test_unknown_extensions_say_which_formats_exist(scene_file, tmp_path, capsys, name, message):
    code, _, err = main(capsys, "render", scene_file, "-o", tmp_path / name)
    assert code == 2
    assert err.startswith("clshade: error: -o:") and message in err and ".exr" in err and ".npy" in err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_encoding_and_exposure(scene_file, tmp_path, capsys):
    for extra, name in ((), "default.png"), (("--linear",), "linear.png"), (("--srgb",), "srgb.png"), \
            (("--encoding", "linear", "--exposure", "1"), "bright.png"):
        assert main(capsys, "render", scene_file, "-o", tmp_path / name, "--size", "40x30", *extra)[0] == 0
    default, linear, srgb, bright = (np.asarray(Image.open(tmp_path / n)).astype(int)
                                     for n in ("default.png", "linear.png", "srgb.png", "bright.png"))
    np.testing.assert_array_equal(default, srgb)
    assert tuple(linear[0, 0, :3]) == (26, 26, 51) and tuple(srgb[0, 0, :3]) == (89, 89, 124)
    assert tuple(bright[0, 0, :3]) == (51, 51, 102)
    code, _, err = main(capsys, "render", scene_file, "-o", tmp_path / "x.png", "--exposure", "nan")
    assert code == 2 and "exposure" in err and not (tmp_path / "x.png").exists()


def test_samples_fit_and_toon_bands(scene_file, tmp_path, capsys, renderer):
    code, out, err = main(capsys, "render", scene_file, "-o", tmp_path / "aa.png", "--size", "40x30",
                          "--samples", "4", "--explain")
    assert code == 0, err and "antialiasing: on (4 samples per pixel" in out
    far = SCENE.replace("[[objects]]", "[[objects]]\ntranslate = [50, 0, 0]")
    (tmp_path / "far.toml").write_text(far)
    assert main(capsys, "render", tmp_path / "far.toml", "-o", tmp_path / "miss.png", "--size", "40x30")[0] == 0
    assert main(capsys, "render", tmp_path / "far.toml", "-o", tmp_path / "fit.png", "--size", "40x30",
                "--fit")[0] == 0
    miss, hit = (np.asarray(Image.open(tmp_path / n))[..., :3].astype(int) for n in ("miss.png", "fit.png"))
    assert np.all(miss == miss[0, 0])                        # the file's camera sees nothing
    assert (np.abs(hit - hit[0, 0]).max(axis=-1) > 10).mean() > 0.2
    from clshade import scenefile
    sf = scenefile.load(scene_file)
    for bands in ((0.5,), (0.2, 0.6)):
        assert main(capsys, "render", scene_file, "-o", tmp_path / "t.png", "--size", "40x30",
                    "--shading", "toon", "--toon-bands", ",".join(map(str, bands)))[0] == 0
        want = renderer.render(sf.scene, 40, 30, shading="toon", toon=bands).to_uint8()
        np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / "t.png")), want)
    with pytest.raises(SystemExit) as exc:
        cli.main(["render", str(scene_file), "-o", str(tmp_path / "t.png"), "--toon-bands", "0.5,x"])
    assert exc.value.code == 2 and "argument --toon-bands: expected comma-separated numbers" in capsys.readouterr().err


def test_view_without_a_display_says_so(scene_file, monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    code, _, err = main(capsys, "view", scene_file)
    assert code == 2
    assert "no display" in err and "--screenshot PATH" in err


def test_demo_help_names_its_options():
    result = run("demo", "--help")
    assert result.returncode == 0
    assert "rest" not in result.stdout and "--out DIR" in result.stdout and "--size WxH" in result.stdout


def test_an_unknown_device_lists_the_devices_on_one_line(scene_file, tmp_path, capsys):
    code, _, err = main(capsys, "render", scene_file, "-o", tmp_path / "a.png", "--device", "NVIDIA-nothing")
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "Available:;" not in err and "the devices here are '" in err and "clshade devices" in err
