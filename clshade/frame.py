"""Frame: one rendered image with the G-buffer, timings and plan it was made with."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plan import Plan
from .raster import GBuffer

#: Frame.timings' stages, in the order a frame runs them; then total, and
#: the device times (kernel, interpolate), which are parts of shade.
STAGES = ("plan", "build", "raster", "tiles", "upload", "shade", "download")
TIMINGS = STAGES + ("total", "kernel", "interpolate", "resolve")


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
    part of shade; interpolate: device time of the G-buffer's position and
    normal planes, part of shade, 0 when the host made them).  shading,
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

    def to_uint8(self) -> np.ndarray:
        """(H, W, 4) uint8: colour clamped to [0, 1] and rounded."""
        return np.floor(np.clip(self.color, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)

    def save(self, path) -> None:
        """Write the frame as an RGBA PNG."""
        from PIL import Image
        Image.fromarray(self.to_uint8(), mode="RGBA").save(str(path))
