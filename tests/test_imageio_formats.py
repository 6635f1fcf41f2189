"""Frame.save / Frame.encode: the format the extension names, the colour
encoding (sRGB by default, or linear), exposure (clshade.imageio_formats)."""
from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest
from PIL import Image

import clshade
from clshade import imageio_formats as fmt
from clshade import shapes


@pytest.fixture(scope="module")
def frame(renderer):
    scene = clshade.Scene([clshade.Object(shapes.sphere(), clshade.Material(diffuse=(0.8, 0.3, 0.2, 0.5)))],
                          [clshade.PointLight((3, 4, 5))],
                          clshade.Camera.look_at((0, 0, 4), (0, 0, 0), (0, 1, 0)),
                          background=(0.1, 0.2, 0.3, 1.0))
    return renderer.render(scene, 40, 30)


def test_srgb_curve_at_known_points():
    np.testing.assert_allclose(fmt.srgb_encode(np.array([0.0, 0.0031308, 0.18, 0.5, 1.0, 2.0])),
                               [0.0, 0.04045, 0.46135, 0.73536, 1.0, 1.0], atol=2e-5)


def test_to_uint8_is_srgb_by_default_and_linear_on_request(frame):
    lin = frame.to_uint8(encoding="linear")
    np.testing.assert_array_equal(lin, np.floor(np.clip(frame.color, 0, 1) * 255 + 0.5).astype(np.uint8))
    srgb = frame.to_uint8()
    np.testing.assert_array_equal(srgb, frame.to_uint8(encoding="srgb"))
    np.testing.assert_array_equal(srgb[..., :3], fmt.quantize(fmt.srgb_encode(frame.color[..., :3])))
    np.testing.assert_array_equal(srgb[..., 3], lin[..., 3])          # alpha is not encoded
    assert frame.color.dtype == np.float32 and frame.color.max() > 0  # the frame itself stays linear


def test_exposure_is_in_stops(frame):
    np.testing.assert_array_equal(frame.to_uint8(encoding="linear", exposure=1.0)[..., :3],
                                  fmt.quantize(np.clip(frame.color[..., :3].astype(np.float64) * 2, 0, 1)))


@pytest.mark.parametrize("kw, match", [({"encoding": "gamma"}, "encoding"), ({"exposure": float("nan")}, "exposure"),
                                       ({"bits": 12}, "bits")])
def test_bad_encoding_arguments_are_named(frame, tmp_path, kw, match):
    with pytest.raises(clshade.ValidationError, match=match):
        frame.save(tmp_path / "a.png", **kw)
    assert not (tmp_path / "a.png").exists()


@pytest.mark.parametrize("name", ["a.png", "a.tif", "a.tiff"])
def test_rgba_formats(frame, tmp_path, name):
    frame.save(tmp_path / name)
    back = np.asarray(Image.open(tmp_path / name))
    assert back.shape == (30, 40, 4)
    np.testing.assert_array_equal(back, frame.to_uint8())


@pytest.mark.parametrize("name, lossy", [("a.jpg", True), ("a.jpeg", True), ("a.bmp", False), ("a.webp", False)])
def test_rgb_formats_are_composited_over_the_background(frame, tmp_path, name, lossy):
    frame.save(tmp_path / name)
    back = np.asarray(Image.open(tmp_path / name)).astype(int)
    assert back.shape == (30, 40, 3)
    rgb = fmt.over_background(frame.color, frame.background)
    want = fmt.quantize(fmt.srgb_encode(rgb)).astype(int)
    diff = np.abs(back - want)
    assert (diff.mean() < 3 and diff.max() < 40) if lossy else diff.max() == 0
    corner = fmt.quantize(fmt.srgb_encode(np.array(frame.background[:3])))
    assert np.abs(back[0, 0] - corner).max() <= (4 if lossy else 0)   # a background pixel


def _read_png16(data: bytes) -> np.ndarray:
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, ihdr = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        ihdr = body if kind == b"IHDR" else ihdr
        idat += body if kind == b"IDAT" else b""
        pos += 12 + n
    w, h, depth, ctype = struct.unpack(">IIBB", ihdr[:10])
    assert (depth, ctype) == (16, 6)
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * 8)
    assert not raw[:, 0].any()
    return raw[:, 1:].copy().view(">u2").reshape(h, w, 4).astype(np.uint16)


def test_sixteen_bit_png(frame, tmp_path):
    frame.save(tmp_path / "a.png", bits=16, encoding="linear")
    got = _read_png16((tmp_path / "a.png").read_bytes())
    want = np.floor(np.clip(frame.color.astype(np.float64), 0, 1) * 65535 + 0.5).astype(np.uint16)
    np.testing.assert_array_equal(got, want)
    assert Image.open(tmp_path / "a.png").size == (40, 30)        # a PNG other readers open
    with pytest.raises(clshade.ValidationError, match="bits: 16 bits per channel is written as .png only"):
        frame.save(tmp_path / "a.jpg", bits=16)


def test_npy_holds_the_linear_colour(frame, tmp_path):
    frame.save(tmp_path / "a.npy", encoding="srgb")
    back = np.load(tmp_path / "a.npy")
    assert back.dtype == frame.color.dtype
    np.testing.assert_array_equal(back, frame.color)


def test_exr_holds_the_linear_colour(frame, tmp_path):
    frame.save(tmp_path / "a.exr")
    data = (tmp_path / "a.exr").read_bytes()
    assert struct.unpack("<ii", data[:8]) == (20000630, 2)
    h, w = frame.color.shape[:2]
    line = 4 * 4 * w
    body = data[len(data) - h * (8 + line):]
    for y in (0, h // 2, h - 1):
        yy, size = struct.unpack("<ii", body[y * (8 + line):y * (8 + line) + 8])
        assert (yy, size) == (y, line)
        abgr = np.frombuffer(body[y * (8 + line) + 8:(y + 1) * (8 + line)], "<f4").reshape(4, w)
        np.testing.assert_array_equal(abgr[::-1].T, frame.color[y])


@pytest.mark.parametrize("name, match", [("out/a", "has no extension; expected one of .png, .jpg"),
                                         ("a.gif", "unknown image format '.gif'.*expected one of .png")])
def test_unknown_extensions_list_the_formats(frame, tmp_path, name, match):
    with pytest.raises(clshade.ValidationError, match=match):
        frame.save(tmp_path / name)


def test_repr_is_short_and_jupyter_gets_a_png(frame):
    text = repr(frame)
    assert text.startswith("Frame(40x30, phong") and "ms)" in text and len(text) < 200
    assert "array" not in text
    png = frame._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


def test_exposure_keeps_the_quick_start_from_saturating(renderer):
    import re
    from pathlib import Path
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    quick_start = re.findall(r"^```python\n(.*?)^```", readme, flags=re.S | re.M)[0]
    names: dict = {}
    exec(quick_start.split("renderer = clshade.Renderer()")[0], names)       # the scene only
    frame = renderer.render(names["scene"], 160, 120)
    covered = frame.gbuffer.face_id >= 0

    def saturated(exposure):
        return (frame.to_uint8(exposure=exposure)[..., :3][covered] == 255).any(axis=1).mean()
    assert saturated(0.0) > 0.3                 # three lights: most of the objects clip
    assert saturated(-1.0) < 0.1                # a stop darker, as the README saves it
