/* interpolate.cl: the G-buffer's position and normal planes on the device.
 *
 * The host rasterizer stores, per pixel, the covering face (face_id, -1 where
 * none) and its perspective-correct barycentrics (3 planes of n_pixels
 * reals).  This kernel makes the eye-space position and (unnormalised) normal
 * planes from them, so that per-pixel shading does not wait for the host to
 * interpolate them:
 *
 *   value = (b0 * v[corner 0] + b1 * v[corner 1]) + b2 * v[corner 2]
 *
 * per component, every operation rounded to `real`: no contraction into
 * fused multiply-adds, so the result is bit for bit what the host computes
 * for GBuffer.position_planes / normal_planes (clshade/raster.py,
 * _interpolate_at).  Pixels without a face get zeros.  Built without
 * -cl-fast-relaxed-math for every precision, for the same reason.
 *
 * Options: CLSHADE_DOUBLE (real = double).  Launch n_pixels work-items or
 * more (the excess returns).
 */
#pragma OPENCL FP_CONTRACT OFF

#include "real.h"

/* parameters: clshade/abi.py KERNELS['interpolate_gbuffer'] (n_pixels, face_id,
 * bary: 3 planes of n_pixels, faces: n_faces * 3 vertex ids, vertex_position
 * and vertex_normal: n_vertices * 3 eye space, position and normal: out, 3
 * planes of n_pixels each) */
__kernel void interpolate_gbuffer(INTERPOLATE_GBUFFER_PARAMS)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const size_t n = (size_t)n_pixels;
    const int f = face_id[i];
    /* empty pixels read face 0 and store zeros: one branch-free path */
    const int face = f >= 0 ? f : 0;
    const real zero = 0;
    const real b0 = bary[i], b1 = bary[n + i], b2 = bary[2 * n + i];
    /* int offsets (the host keeps 3 * n_faces and 3 * n_vertices below 2^31):
     * PoCL's vectoriser then gathers 8 lanes at a time instead of 4 */
    const int c0 = 3 * faces[3 * face];
    const int c1 = 3 * faces[3 * face + 1];
    const int c2 = 3 * faces[3 * face + 2];
#pragma unroll
    for (int k = 0; k < 3; ++k) {
        const real p0 = b0 * vertex_position[c0 + k], p1 = b1 * vertex_position[c1 + k];
        const real p2 = b2 * vertex_position[c2 + k];
        position[k * n + i] = f >= 0 ? (p0 + p1) + p2 : zero;
        const real n0 = b0 * vertex_normal[c0 + k], n1 = b1 * vertex_normal[c1 + k];
        const real n2 = b2 * vertex_normal[c2 + k];
        normal[k * n + i] = f >= 0 ? (n0 + n1) + n2 : zero;
    }
}
