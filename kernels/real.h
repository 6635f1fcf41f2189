/* The kernels' real type, one definition for every kernel: float, or double
 * under CLSHADE_DOUBLE (needs cl_khr_fp64).  Holds no maths, so kernels that
 * must build without fast-math or FMA contraction can
 * include it as well as lighting.h does. */
#ifndef CLSHADE_REAL_H
#define CLSHADE_REAL_H

#ifdef CLSHADE_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
typedef double4 real4;     /* one RGBA colour */
#else
typedef float real;
typedef float4 real4;
#endif

#endif /* CLSHADE_REAL_H */
