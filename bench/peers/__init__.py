"""Peers the lighting kernel is measured against, in the same run:

numpy_shade  the same shading, vectorised numpy in float32 (bench-only code)
c_shade      the same shading in C with OpenMP, compiled at bench time with the
             system compiler in three builds (plain -O3, the kernel's own pow
             without fast-math, -ffast-math), loaded with ctypes
roofline     OpenCL copy kernels over the same bytes and an FMA microkernel:
             the device's memory and compute ceilings
moderngl_peer  a whole frame in OpenGL (moderngl, standalone EGL: Mesa's
             llvmpipe without a GPU) with the same per-fragment Blinn-Phong,
             float RGBA read back
"""
