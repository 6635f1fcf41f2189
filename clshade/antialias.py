"""Supersampling antialiasing: the sample grid, its validation and its cost.

``Renderer.render(..., samples=N)`` with N = 1, 4, 9 or 16 rasterizes and
shades on an ordered k x k grid per pixel (k = sqrt(N)): the G-buffer is made
at (k W) x (k H) samples, every sample is lit as a pixel of that larger
image, and the resolve kernel (kernels/resolve.cl) averages each pixel's k x k
block on the device (a box filter) into the W x H frame.  ``Frame.gbuffer`` is
then the sample-resolution G-buffer (relight it with the same ``samples``).

Why an ordered grid: it is the larger image of the same rasterizer, so the
rasterizer's conventions (fill rule, depth ties, watertightness) hold per
sample with no new code; a rotated grid would catch near-horizontal and
near-vertical edges better for the same N, at the cost of one raster pass
per sample offset.  Shading runs per sample (SSAA), not once per pixel per
face (MSAA): that option is not implemented.
"""
from __future__ import annotations

import math
import threading

import numpy as np

from .errors import ValidationError

#: Sample counts per pixel: ordered k x k grids, k = 1 .. 4.
SAMPLE_COUNTS = (1, 4, 9, 16)


class SampleScratch:
    """The device buffer of a supersampled frame's sample colours, kept for the
    next frame of the same size: on a CPU device a new buffer's first touch
    costs page faults, about as much as the kernel that writes it.  Only the
    latest size is kept; taking and giving back is thread-safe (two frames at
    once get two buffers)."""

    def __init__(self):
        self._free: dict = {}
        self._lock = threading.Lock()

    def take(self, memory, nbytes: int):
        """A READ_WRITE buffer of nbytes (memory: the frame's DeviceMemory)."""
        with self._lock:
            found = self._free.pop(nbytes, None)
        return found if found is not None else memory.intermediate(nbytes)

    def give(self, nbytes: int, buffer) -> None:
        """Keep buffer (no kernel using it any more) for the next frame."""
        with self._lock:
            self._free = {nbytes: buffer}


def grid_factor(samples) -> int:
    """k of the k x k ordered grid for samples per pixel (one of SAMPLE_COUNTS)."""
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or int(samples) not in SAMPLE_COUNTS:
        raise ValidationError(f"samples: expected one of {', '.join(map(str, SAMPLE_COUNTS))} "
                              f"(samples per pixel on an ordered grid), got {samples!r}")
    return math.isqrt(int(samples))


def sample_size(width: int, height: int, samples) -> tuple[int, int]:
    """(width, height) of the sample grid of a width x height frame; ValidationError
    when it exceeds the rasterizer's 16384 per side."""
    k = grid_factor(samples)
    sw, sh = width * k, height * k
    if max(sw, sh) > 16384:
        raise ValidationError(f"samples: {samples} samples per pixel make a {sw}x{sh} sample grid, over "
                              f"16384 per side; use fewer samples or a smaller image")
    return sw, sh


def bytes_per_sample(precision: str, attributes: bool = True) -> int:
    """Host bytes one sample holds in a frame's G-buffer and sample colours:
    face id, material id, depth (4 bytes each), barycentrics (3 reals),
    position and normal planes (6 reals, when made on the host or the
    device), the sample's RGBA (4 reals)."""
    real = 8 if precision == "double" else 4
    return 12 + real * (3 + (6 if attributes else 0) + 4)


def reason(samples: int, width: int, height: int, precision: str) -> str:
    """Why the plan's antialiasing line is on or off, with the memory it costs."""
    if samples == 1:
        return "1 sample per pixel; samples=4, 9 or 16 supersample"
    k = grid_factor(samples)
    per = bytes_per_sample(precision)
    total = per * samples * width * height / 2 ** 20
    return (f"{samples} samples per pixel, ordered {k}x{k} grid: G-buffer and shading at "
            f"{width * k}x{height * k}, box-filter resolve on the device; about {per} bytes per sample, "
            f"{total:.1f} MiB for the frame")


def box_resolve(samples_rgba: np.ndarray, k: int) -> np.ndarray:
    """The resolve on the host, for tests: (k H, k W, C) -> (H, W, C), the mean
    of each k x k block, float64."""
    s = np.asarray(samples_rgba, dtype=np.float64)
    h, w = s.shape[0] // k, s.shape[1] // k
    return s.reshape(h, k, w, k, -1).mean(axis=(1, 3))


def edge_pixels(gbuffer, k: int) -> np.ndarray:
    """(H, W) bool: the pixels of a k x k supersampled G-buffer whose samples do
    not all see the same object (or all the background): silhouettes and the
    borders between objects, where aliasing shows."""
    fid = gbuffer.face_id
    h, w = fid.shape[0] // k, fid.shape[1] // k
    obj = np.where(fid >= 0, gbuffer.material_id, -1).reshape(h, k, w, k)
    return obj.min(axis=(1, 3)) != obj.max(axis=(1, 3))


def edge_error(color, reference, edges) -> float:
    """RMS over the edge pixels of the displayed RGB (both clamped to [0, 1])
    against a reference: color, reference (H, W, 3|4) float; edges (H, W) bool."""
    d = np.clip(np.asarray(color, np.float64)[..., :3], 0, 1) - np.clip(np.asarray(reference)[..., :3], 0, 1)
    return float(np.sqrt(np.mean(d[edges] ** 2))) if edges.any() else 0.0
