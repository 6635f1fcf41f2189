"""The device's memory roofline: OpenCL copy kernels over the same bytes the
shading kernel moves.

The per-pixel kernel reads 7 planes (position xyz, normal xyz: real each;
material: int32) and writes 4 reals (RGBA) per pixel.  Two copies measure
what the memory system gives for that traffic:

copy_float4   a plain float4 copy, bytes read = bytes written = half the
              shading kernel's total: the best streaming bandwidth;
copy_planes   the shading kernel's exact access pattern (the same 7 planes
              in, the same interleaved RGBA out) with no arithmetic.

The bandwidth ceiling is the better of the two (bytes moved / device
seconds).  The lighting kernel is bound by arithmetic, not memory, so the
bandwidth alone is no limit for it: compute_peak() measures the device's
arithmetic ceiling with an FMA microkernel (float8 multiply-adds in eight
independent chains per work-item), and attainable() is the roofline
min(compute peak, intensity x bandwidth) at the kernel's arithmetic
intensity (FLOP per byte moved).

The kernel's FLOP count is an estimate, counted by hand from
kernels/lighting.h (FLOPS_PER_PIXEL, FLOPS_PER_PIXEL_LIGHT): every add,
multiply, divide and square root counts one; comparisons, selects, min/max
and bit operations count none; the pow polynomial is counted as written
(log2: 19, exp2: 18)."""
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

FMA_SOURCE = r"""
__kernel void fma_peak(const int iters, const float b, const float c, __global float *out)
{
    const float s = (float)get_global_id(0) * 1e-9f;
    float8 a0 = s, a1 = s + 1, a2 = s + 2, a3 = s + 3, a4 = s + 4, a5 = s + 5, a6 = s + 6, a7 = s + 7;
    for (int i = 0; i < iters; ++i) {           /* eight chains: enough to hide FMA latency */
        a0 = a0 * b + c; a1 = a1 * b + c; a2 = a2 * b + c; a3 = a3 * b + c;
        a4 = a4 * b + c; a5 = a5 * b + c; a6 = a6 * b + c; a7 = a7 * b + c;
    }
    const float8 t = ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7));
    out[get_global_id(0)] = t.s0 + t.s1 + t.s2 + t.s3 + t.s4 + t.s5 + t.s6 + t.s7;   /* keeps it live */
}
"""

# Estimated FLOPs of the float Blinn-Phong kernel (see the module docstring).
# A unit vector (scale by the largest component, length, reciprocal, three
# products) is 14.  Per pixel: N and E made unit (2 x 14) and the ambient (3).
# Per point light with attenuation: L = Lpos - p w (6) made unit (14),
# attenuation 1 / (kc + kl d + kq d^2) (6), L.N (5), H = L + E (3) made unit
# (14), N.H (5), the power y * log2 then exp2 (1 + 19 + 18), the weight
# has_normal * att * spot (2) and the sum into RGB (15).
FLOPS_PER_PIXEL = 31
FLOPS_PER_PIXEL_LIGHT = 108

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


def kernel_flops(n_pixels: int, n_lights: int) -> float:
    """Estimated FLOPs of one shade_pixels pass (the module docstring says how)."""
    return float(n_pixels) * (FLOPS_PER_PIXEL + FLOPS_PER_PIXEL_LIGHT * n_lights)


def compute_peak(context, queue, repeats: int = 5, warmup: int = 1) -> dict:
    """The device's float multiply-add throughput (FLOP/s, an FMA = 2) from
    the FMA microkernel, with its spread over repeats."""
    import statistics
    prg = cl.Program(context, FMA_SOURCE).build(options="-cl-mad-enable")
    kernel = cl.Kernel(prg, "fma_peak")
    device = queue.device
    n = max(int(device.max_compute_units), 1) * 1024
    iters = 8192
    out = cl.Buffer(context, cl.mem_flags.WRITE_ONLY, size=n * 4)
    kernel.set_args(np.int32(iters), np.float32(0.999), np.float32(1e-3), out)
    flops = float(n) * iters * 8 * 8 * 2
    rates = []
    for r in range(warmup + repeats):
        ev = cl.enqueue_nd_range_kernel(queue, kernel, (n,), None)
        ev.wait()
        if r >= warmup:
            rates.append(flops / _seconds(ev))
    return {"flops_per_s": float(statistics.median(rates)), "samples": rates, "work_items": n,
            "iterations": iters, "method": "float8 a = a * b + c, 8 independent chains, -cl-mad-enable"}


def attainable(intensity: float, compute_flops_per_s: float, bytes_per_s: float) -> float:
    """The roofline: FLOP/s attainable at `intensity` FLOP per byte."""
    return min(compute_flops_per_s, intensity * bytes_per_s)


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
