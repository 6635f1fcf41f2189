"""What a frame's image file holds: format by extension, colour encoding, exposure.

This module decides WHAT is written (the bytes of the file); writing them
to disk is the caller's (Frame.save, the command line).

Formats, chosen by the path's extension (:data:`FORMATS`):

- ``.png``: RGBA, 8 bits per channel, or 16 with ``bits=16``;
- ``.jpg``/``.jpeg``, ``.bmp``, ``.webp``: RGB, composited over the
  frame's background colour (these formats have no alpha, or JPEG's none);
- ``.tif``/``.tiff``: RGBA, 8 bits per channel;
- ``.exr``: OpenEXR, the linear float colour (RGBA, 32-bit float,
  uncompressed scanlines; written here, no library needed);
- ``.npy``: the linear float colour array itself, (H, W, 4), as numpy saves it.

Colour encoding (:data:`ENCODINGS`) of the integer formats: ``"srgb"`` (the
default, :data:`DEFAULT_ENCODING`: the sRGB transfer curve, what image
viewers and monitors expect, so that the picture looks like the lighting
computed) or ``"linear"`` (the lighting's values as they are, clamped: the
lecture's numbers, darker and more contrasty on a monitor).  Float formats
always hold the linear colour.  ``exposure`` scales the linear RGB by
2**exposure (stops) first, in every format; alpha is never encoded.
``Frame.color`` itself stays linear and unclamped.
"""
from __future__ import annotations

import io
import struct
import zlib
from pathlib import Path

import numpy as np

from . import validate as v
from .errors import ValidationError

#: Colour encodings of the integer formats.
ENCODINGS = ("srgb", "linear")
#: The encoding of 8- and 16-bit images unless told otherwise.
DEFAULT_ENCODING = "srgb"
#: Extension -> (Pillow format name or our own writer, what the file holds).
FORMATS = {
    ".png": ("PNG", "RGBA, 8 bits per channel (16 with bits=16)"),
    ".jpg": ("JPEG", "RGB over the background, 8 bits"),
    ".jpeg": ("JPEG", "RGB over the background, 8 bits"),
    ".bmp": ("BMP", "RGB over the background, 8 bits"),
    ".webp": ("WEBP", "RGB over the background, 8 bits, lossless"),
    ".tif": ("TIFF", "RGBA, 8 bits per channel"),
    ".tiff": ("TIFF", "RGBA, 8 bits per channel"),
    ".exr": ("EXR", "OpenEXR: linear float32 RGBA"),
    ".npy": ("NPY", "numpy array: linear float (H, W, 4)"),
}
#: Formats without alpha: composited over the background.
_RGB_ONLY = ("JPEG", "BMP", "WEBP")
_FLOAT = ("EXR", "NPY")


def formats_text() -> str:
    """One line naming every extension, for error messages and --help."""
    return ", ".join(FORMATS)


def check_encoding(encoding) -> str:
    """encoding (None: DEFAULT_ENCODING), validated."""
    return DEFAULT_ENCODING if encoding is None else v.choice("encoding", encoding, ENCODINGS)


def check_exposure(exposure) -> float:
    """exposure in stops: a finite number in [-32, 32]."""
    return float(v.scalar("exposure", exposure, minimum=-32.0, maximum=32.0))


def check_bits(bits) -> int:
    if isinstance(bits, bool) or bits not in (8, 16):
        raise ValidationError(f"bits: expected 8 or 16 bits per channel, got {bits!r}")
    return int(bits)


def format_of(path, bits: int = 8, name: str = "output") -> str:
    """The format name of path's extension (see FORMATS); ValidationError
    (naming the argument: name) and the formats that exist for a missing or
    unknown one, or bits=16 where the format has no 16-bit form."""
    suffix = Path(str(path)).suffix.lower()
    if not suffix:
        raise ValidationError(f"{name}: {str(path)!r} has no extension; expected one of {formats_text()}")
    if suffix not in FORMATS:
        raise ValidationError(f"{name}: unknown image format {suffix!r} in {str(path)!r}; expected one of "
                              f"{formats_text()}")
    name = FORMATS[suffix][0]
    if check_bits(bits) == 16 and name != "PNG":
        raise ValidationError(f"bits: 16 bits per channel is written as .png only, got {suffix!r}")
    return name


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """The sRGB transfer curve (IEC 61966-2-1) of linear values in [0, 1], float64."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def display(color: np.ndarray, encoding=None, exposure=0.0) -> np.ndarray:
    """(H, W, 4) float64 in [0, 1]: RGB times 2**exposure, clamped and encoded
    (srgb or linear); alpha clamped."""
    encoding, exposure = check_encoding(encoding), check_exposure(exposure)
    c = np.asarray(color, dtype=np.float64).copy()
    c[..., :3] *= 2.0 ** exposure
    c[..., :3] = srgb_encode(c[..., :3]) if encoding == "srgb" else np.clip(c[..., :3], 0.0, 1.0)
    c[..., 3:] = np.clip(c[..., 3:], 0.0, 1.0)
    return c


def quantize(values: np.ndarray, bits: int = 8) -> np.ndarray:
    """[0, 1] floats rounded to uint8 (bits=8) or uint16 (bits=16)."""
    top = 255.0 if bits == 8 else 65535.0
    return np.floor(np.asarray(values) * top + 0.5).astype(np.uint8 if bits == 8 else np.uint16)


def over_background(color: np.ndarray, background) -> np.ndarray:
    """(H, W, 3) float64: linear RGB composited over the opaque background RGB
    by the frame's alpha (background pixels come out as the background)."""
    c = np.asarray(color, dtype=np.float64)
    a = np.clip(c[..., 3:4], 0.0, 1.0)
    return c[..., :3] * a + np.asarray(background, dtype=np.float64)[:3] * (1.0 - a)


def _png16(rgba16: np.ndarray) -> bytes:
    """A 16-bit RGBA PNG of (H, W, 4) uint16 (Pillow writes 16-bit greyscale only)."""
    h, w = rgba16.shape[:2]
    rows = np.ascontiguousarray(rgba16.astype(">u2")).view(np.uint8).reshape(h, w * 8)
    raw = np.concatenate([np.zeros((h, 1), np.uint8), rows], axis=1)     # filter type 0 per row

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", w, h, 16, 6, 0, 0, 0)     # 16 bits, colour type 6: RGBA
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw.tobytes(), 6))
            + chunk(b"IEND", b""))


def _exr(rgba: np.ndarray) -> bytes:
    """An uncompressed scanline OpenEXR file of (H, W, 4) linear RGBA as 32-bit floats."""
    h, w = rgba.shape[:2]
    names = ("A", "B", "G", "R")           # channels in the file are sorted by name

    def attr(name: str, kind: str, data: bytes) -> bytes:
        return name.encode() + b"\0" + kind.encode() + b"\0" + struct.pack("<i", len(data)) + data
    chlist = b"".join(n.encode() + b"\0" + struct.pack("<iB3xii", 2, 0, 1, 1) for n in names) + b"\0"
    box = struct.pack("<iiii", 0, 0, w - 1, h - 1)
    header = (struct.pack("<ii", 20000630, 2)
              + attr("channels", "chlist", chlist) + attr("compression", "compression", b"\0")
              + attr("dataWindow", "box2i", box) + attr("displayWindow", "box2i", box)
              + attr("lineOrder", "lineOrder", b"\0") + attr("pixelAspectRatio", "float", struct.pack("<f", 1.0))
              + attr("screenWindowCenter", "v2f", struct.pack("<ff", 0.0, 0.0))
              + attr("screenWindowWidth", "float", struct.pack("<f", 1.0)) + b"\0")
    planes = np.asarray(rgba, dtype="<f4")[..., [3, 2, 1, 0]]          # A B G R
    line = 4 * w * 4
    start = len(header) + 8 * h
    offsets = struct.pack(f"<{h}Q", *(start + y * (8 + line) for y in range(h)))
    body = b"".join(struct.pack("<ii", y, line) + np.ascontiguousarray(planes[y].T).tobytes() for y in range(h))
    return header + offsets + body


def encode(color: np.ndarray, path, *, background=(0.0, 0.0, 0.0, 1.0), encoding=None, exposure=0.0,
           bits: int = 8) -> bytes:
    """The bytes of the image file path's extension asks for.

    color: (H, W, 4) linear RGBA (Frame.color); background: the RGB(A) that
    formats without alpha are composited over; encoding, exposure, bits: see
    the module.  Every argument is checked before anything is encoded."""
    name = format_of(path, bits)
    encoding, exposure = check_encoding(encoding), check_exposure(exposure)
    c = np.asarray(color)
    if c.ndim != 3 or c.shape[2] != 4:
        raise ValidationError(f"color: expected (H, W, 4) RGBA, got shape {c.shape}")
    if name in _FLOAT:
        linear = c.astype(np.float64).copy()
        linear[..., :3] *= 2.0 ** exposure
        if name == "NPY":
            out = io.BytesIO()
            np.save(out, linear.astype(c.dtype))
            return out.getvalue()
        return _exr(linear)
    if name in _RGB_ONLY:
        rgb = over_background(c, background)
        img = quantize(display(np.concatenate([rgb, np.ones(rgb.shape[:2] + (1,))], axis=-1),
                               encoding, exposure)[..., :3])
        mode = "RGB"
    else:
        shown = display(c, encoding, exposure)
        if bits == 16:
            return _png16(quantize(shown, 16))
        img, mode = quantize(shown), "RGBA"
    from PIL import Image
    out = io.BytesIO()
    options = {"lossless": True} if name == "WEBP" else {"quality": 95, "subsampling": 0} if name == "JPEG" else {}
    Image.fromarray(np.ascontiguousarray(img), mode=mode).save(out, format=name, **options)
    return out.getvalue()
