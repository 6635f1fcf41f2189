"""The device's memory roofline: OpenCL copy kernels over the same bytes the
shading kernel moves.

The per-pixel kernel reads 7 planes (position xyz, normal xyz: real each;
material: int32) and writes 4 reals (RGBA) per pixel.  Two copies measure
what the memory system gives for that traffic:

copy_float4   a plain float4 copy, bytes read = bytes written = half the
              shading kernel's total: the best streaming bandwidth;
copy_planes   the shading kernel's exact access pattern (the same 7 planes
              in, the same interleaved RGBA out) with no arithmetic.

The roofline is the better of the two (bytes moved / device seconds)."""
from __future__ import annotations

import numpy as np
import pyopencl as cl

SOURCE = r"""
__kernel void copy_float4(const long n, __global const float4 *src, __global float4 *dst)
{
    const size_t i = get_global_id(0);
    if (i < (size_t)n) dst[i] = src[i];
}

__kernel void copy_planes(const int n_pixels, __global const float *position,
                          __global const float *normal, __global const int *material,
                          __global float *color)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const size_t n = (size_t)n_pixels;
    const float m = (float)material[i];
    color[4 * i + 0] = position[i] + normal[i];
    color[4 * i + 1] = position[n + i] + normal[n + i];
    color[4 * i + 2] = position[2 * n + i] + normal[2 * n + i];
    color[4 * i + 3] = m;
}
"""

BYTES_READ_PER_PIXEL = 6 * 4 + 4     # float32 position + normal planes, int32 material
BYTES_WRITTEN_PER_PIXEL = 4 * 4      # RGBA float32


def shading_bytes(n_pixels: int) -> int:
    """Bytes the float shade_pixels kernel moves for n_pixels (read + write)."""
    return n_pixels * (BYTES_READ_PER_PIXEL + BYTES_WRITTEN_PER_PIXEL)


def _seconds(event) -> float:
    return (event.profile.end - event.profile.start) * 1e-9


def measure(context, queue, n_pixels: int, repeats: int = 5, warmup: int = 2) -> dict:
    """Median device time and bandwidth (bytes/s) of each copy for n_pixels."""
    mf = cl.mem_flags
    prg = cl.Program(context, SOURCE).build()
    k4 = cl.Kernel(prg, "copy_float4")
    kp = cl.Kernel(prg, "copy_planes")
    total = shading_bytes(n_pixels)
    n4 = total // 2 // 16
    src = cl.Buffer(context, mf.READ_ONLY, size=n4 * 16)
    dst = cl.Buffer(context, mf.WRITE_ONLY, size=n4 * 16)
    cl.enqueue_fill_buffer(queue, src, np.float32(1), 0, n4 * 16)
    pos = cl.Buffer(context, mf.READ_ONLY, size=n_pixels * 12)
    nrm = cl.Buffer(context, mf.READ_ONLY, size=n_pixels * 12)
    mat = cl.Buffer(context, mf.READ_ONLY, size=n_pixels * 4)
    col = cl.Buffer(context, mf.WRITE_ONLY, size=n_pixels * 16)
    for b, size in ((pos, n_pixels * 12), (nrm, n_pixels * 12), (mat, n_pixels * 4)):
        cl.enqueue_fill_buffer(queue, b, np.float32(0.5), 0, size)
    queue.finish()
    out = {}
    runs = {
        "copy_float4": (k4, (np.int64(n4), src, dst), n4, n4 * 32),
        "copy_planes": (kp, (np.int32(n_pixels), pos, nrm, mat, col), n_pixels, total),
    }
    for name, (kernel, args, n, nbytes) in runs.items():
        kernel.set_args(*args)
        gsize = ((n + 63) // 64) * 64
        times = []
        for r in range(warmup + repeats):
            ev = cl.enqueue_nd_range_kernel(queue, kernel, (gsize,), None)
            ev.wait()
            if r >= warmup:
                times.append(_seconds(ev))
        t = float(np.median(times))
        out[name] = {"seconds": t, "bytes": int(nbytes), "bytes_per_s": nbytes / t}
    out["roofline_bytes_per_s"] = max(out["copy_float4"]["bytes_per_s"], out["copy_planes"]["bytes_per_s"])
    return out


def host_copy_bandwidth(n_bytes: int, repeats: int = 5) -> float:
    """numpy memcpy bandwidth on the host (bytes read + written per second), for context."""
    import time
    a = np.ones(n_bytes // 8, np.float64)
    b = np.empty_like(a)
    np.copyto(b, a)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        np.copyto(b, a)
        times.append(time.perf_counter() - t0)
    return 2 * a.nbytes / float(np.median(times))
