"""Frame: one rendered image with the G-buffer, timings and plan it was made with."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plan import Plan
from .raster import GBuffer

#: Frame.timings' stages, in the order a frame runs them; then total, and
#: the device times (kernel, resolve), which are parts of shade.
STAGES = ("plan", "build", "raster", "tiles", "upload", "shade", "download")
TIMINGS = STAGES + ("total", "kernel", "resolve")


@dataclass(frozen=True)
class Frame:
    """One rendered frame.

    color: (H, W, 4) RGBA, float32 (float64 for precision='double'), linear and
    unclamped (several lights can sum above 1; to_uint8 and save clamp).
    gbuffer: the GBuffer it was shaded from.  timings: seconds per stage
    (plan: settings, feature analysis and light culling; build: kernel
    compilation, 0 once cached; raster; tiles: the lights packed and, for
    tiled plans, the per-tile light lists; upload; shade; download; total;
    kernel: device time of the lighting kernels from OpenCL profiling events,
    part of shade).  shading,
    specular, precision, rasterizer: how it was made (rasterizer: the
    setting; a relit G-buffer was not rasterized again); plan: what was
    simulated and why (Plan.explain()).  samples: samples per pixel
    (clshade.antialias); above 1 the gbuffer is the sample-resolution one and
    timings' resolve is the device time of the box filter (0 otherwise)."""
    color: np.ndarray
    gbuffer: GBuffer
    timings: dict
    shading: str
    specular: str
    precision: str
    device: str = ""
    plan: Plan | None = None
    rasterizer: str = ""
    samples: int = 1

    background: tuple = (0.0, 0.0, 0.0, 1.0)

    def to_uint8(self, encoding=None, exposure=0.0) -> np.ndarray:
        """(H, W, 4) uint8 for display: RGB times 2**exposure (stops), clamped to
        [0, 1] and encoded (encoding: 'srgb', the default, or 'linear'; see
        clshade.imageio_formats), rounded; alpha clamped and rounded."""
        from .imageio_formats import display, quantize
        return quantize(display(self.color, encoding, exposure))

    def encode(self, path, *, encoding=None, exposure=0.0, bits: int = 8) -> bytes:
        """The bytes of the image file path's extension asks for (PNG, JPEG,
        BMP, WebP, TIFF, OpenEXR, .npy; see clshade.imageio_formats)."""
        from .imageio_formats import encode
        return encode(self.color, path, background=self.background, encoding=encoding, exposure=exposure,
                      bits=bits)

    def save(self, path, *, encoding=None, exposure=0.0, bits: int = 8) -> None:
        """Write the frame in the format path's extension names: .png (RGBA,
        bits=8 or 16), .jpg/.jpeg, .bmp, .webp (RGB over the background),
        .tif/.tiff (RGBA), .exr or .npy (linear float RGBA).  encoding: 'srgb'
        (default) or 'linear' for the integer formats; exposure: stops.
        Written atomically: an existing file is replaced whole or left as it
        was, and a symbolic link is refused (clshade.atomicio)."""
        from .atomicio import write_bytes
        write_bytes(path, self.encode(path, encoding=encoding, exposure=exposure, bits=bits))

    def __repr__(self) -> str:
        h, w = self.color.shape[:2]
        total = self.timings.get("total") if isinstance(self.timings, dict) else None
        ms = f", {total * 1e3:.1f} ms" if isinstance(total, (int, float)) else ""
        aa = f", {self.samples} samples" if self.samples != 1 else ""
        return (f"Frame({w}x{h}, {self.shading}, specular={self.specular}, precision={self.precision}{aa}, "
                f"device={self.device.split(' [')[0] or '?'}{ms})")

    def _repr_png_(self) -> bytes:
        """Jupyter's inline picture: the frame as an sRGB PNG."""
        return self.encode("frame.png")
