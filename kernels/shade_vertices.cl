/* shade_vertices.cl: the same lighting over point sets other than pixels.
 *
 *   shade_vertices   lighting at n points (mesh vertices for Gouraud, face
 *                    centroids with Newell normals for flat, or arbitrary
 *                    points for Renderer.shade_points); planes as in
 *                    shade_pixels.cl, output RGBA interleaved n * 4.  VW
 *                    points per work-item, the last work-items shifted back
 *                    as in shade_pixels.cl (needs n >= VW).
 *   gouraud_resolve  per pixel: the face's three vertex colours blended by the
 *                    G-buffer's perspective-correct barycentrics.
 *   flat_resolve     per pixel: the colour of the pixel's face.
 * In both resolves face_id < 0 marks an empty pixel, which gets the background.
 */
#include "lighting.h"

/* parameters: clshade/abi.py KERNELS['shade_vertices'] (n_points, position,
 * normal, material, LIGHTING_PARAMS, color) */
__kernel void shade_vertices(SHADE_VERTICES_PARAMS)
{
    const size_t n = (size_t)n_points;
    /* fewer points than one work-item's VW (n = 0 included): n - VW below would wrap */
    if (n < (size_t)VW) return;
    size_t base = get_global_id(0) * VW;
    base = base + VW <= n ? base : n - VW;
    int mat[VW];
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) mat[j] = material[base + j];
    const clshade_material m = clshade_load_material(materials, mat);
    realv c[4];
    clshade_light(LOADV(position, base), LOADV(position, n + base), LOADV(position, 2 * n + base),
                  LOADV(normal, base), LOADV(normal, n + base), LOADV(normal, 2 * n + base),
                  &m, LIGHTING_ARGS, (__global const int *)0, 0, 0, c);
    clshade_store_rgba(color + 4 * base, c[0], c[1], c[2], c[3]);
}

/* parameters: clshade/abi.py KERNELS['gouraud_resolve'] (n_pixels, face_id,
 * bary: 3 planes of n_pixels, faces: n_faces * 3 vertex ids, vertex_color:
 * n_vertices * 4, bg_r .. bg_a, color) */
__kernel void gouraud_resolve(GOURAUD_RESOLVE_PARAMS)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const size_t n = (size_t)n_pixels;
    const int f = face_id[i];
    /* RGBA as one 4-vector: three vector loads and multiply-adds per pixel */
    real4 c = (real4)(bg_r, bg_g, bg_b, bg_a);
    if (f >= 0) {
        const real b0 = bary[i], b1 = bary[n + i], b2 = bary[2 * n + i];
        __global const int *corner = faces + 3 * (size_t)f;
        c = b0 * clshade_load_rgba(vertex_color, corner[0]) + b1 * clshade_load_rgba(vertex_color, corner[1])
            + b2 * clshade_load_rgba(vertex_color, corner[2]);
    }
    clshade_put_rgba(color, i, c);
}

/* parameters: clshade/abi.py KERNELS['flat_resolve'] (n_pixels, face_id,
 * face_color: n_faces * 4, bg_r .. bg_a, color) */
__kernel void flat_resolve(FLAT_RESOLVE_PARAMS)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const int f = face_id[i];
    clshade_put_rgba(color, i, f >= 0 ? clshade_load_rgba(face_color, f) : (real4)(bg_r, bg_g, bg_b, bg_a));
}
