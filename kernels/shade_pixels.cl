/* shade_pixels.cl: per-pixel lighting over a G-buffer (Phong shading, toon).
 *
 * The G-buffer arrives as planes (structure of arrays): position and normal
 * are 3 * n_pixels reals (x plane, then y, then z), eye space; material holds
 * the material index per pixel, -1 where no surface covers the pixel.  Output
 * is RGBA interleaved, n_pixels * 4 reals: the frame's colour image.
 *
 * Each work-item shades VW consecutive pixels (lighting.h); launch
 * ceil(n_pixels / VW) work-items or more: with VW > 1 the last ones shift
 * back to end at the last pixel (rewriting a few pixels with identical
 * values), with VW = 1 those past the last pixel return, so nothing is read
 * or written out of bounds.  Needs n_pixels >= VW.  A work-item
 * whose pixels are all background stores the background colour and stops.
 *
 * shade_barycentrics is the same per-pixel shading on the rasterizer's own
 * output: the covering face per pixel (face_id, -1 where none) and its
 * perspective-correct barycentrics (3 planes of n_pixels reals), with the
 * mesh's eye-space vertex positions and normals.  It interpolates each
 * pixel's position and normal as the host's GBuffer.position_planes and
 * normal_planes do, with the same rounded operations in the same order (no
 * contraction into multiply-adds), so its image is shade_pixels' on those
 * planes, bit for bit, without writing them out and reading them back.
 *
 * With TILED, the range-limited lights (extra_lights) are culled per screen
 * tile of TILE_SIZE x TILE_SIZE pixels on the host: tile t's lights are
 * tile_lights[tile_offsets[t] .. tile_offsets[t + 1]).  A work-item's VW
 * pixels must then lie in one tile (the host uses a narrower VW, 8 or 1,
 * unless the image width is a multiple of VW).
 */
#include "lighting.h"

#ifndef TILE_SIZE
#define TILE_SIZE 16
#endif

/* A work-item's start: its first pixel *base (with VW > 1 the last
 * work-items shift back to end at pixel n - 1; with VW = 1 those past it
 * return: Intel's CPU compiler, which runs 16 scalar work-items as one
 * vector, then sees 16 consecutive pixels and loads each plane as one
 * vector, where the shifted index made every plane's load a gather, 18 in
 * its build log, now 11, the material records), the lanes' materials mat[j] (background pixels as
 * material 0) and whether each is covered, lit[j], from the material plane
 * (-1: background).  Returns 0 when there is nothing to shade: fewer pixels
 * than VW (n - VW would wrap), or only background, whose colour it stores
 * (a uniform branch per work-item). */
CLSHADE_INLINE int clshade_begin_pixels(size_t n, __global const int *material, real bg_r, real bg_g, real bg_b,
                                        real bg_a, __global real *color, size_t *base, int *mat, int *lit)
{
    if (n < (size_t)VW) return 0;
#if VW == 1
    if (get_global_id(0) >= n) return 0;
    *base = get_global_id(0);
#else
    const size_t first = get_global_id(0) * VW;
    *base = first + VW <= n ? first : n - VW;
#endif
    int any_lit = 0;
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) {
        const int m = material[*base + j];
        lit[j] = m >= 0;
        any_lit |= lit[j];
        mat[j] = m > 0 ? m : 0;     /* background pixels are lit as material 0, then replaced */
    }
    if (!any_lit)
        clshade_store_rgba(color + 4 * *base, RV(bg_r), RV(bg_g), RV(bg_b), RV(bg_a));
    return any_lit;
}

/* Light VW pixels from base on, at eye-space positions p* and (unnormalised)
 * normals n*, and store their colours; lanes not lit take the background. */
CLSHADE_INLINE void clshade_shade_lanes(size_t base, const int *mat, const int *lit,
                                        realv px, realv py, realv pz, realv nx, realv ny, realv nz,
                                        real bg_r, real bg_g, real bg_b, real bg_a, LIGHTING_PARAMS,
                                        int image_width, int tiles_x, __global const int *tile_offsets,
                                        __global const int *tile_lights, __global real *color)
{
    int begin = 0, end = 0;
#ifdef TILED
    /* x from y rather than with %: clang turns a / and % pair into an LLVM
     * freeze instruction, which Oclgrind 21.10's uninitialised-value check
     * cannot run (docs/devices.md) */
    const int y = (int)(base / (size_t)image_width), x = (int)(base - (size_t)y * (size_t)image_width);
    const int tile = (y / TILE_SIZE) * tiles_x + x / TILE_SIZE;
    begin = tile_offsets[tile];
    end = tile_offsets[tile + 1];
#endif
    const clshade_material m = clshade_load_material(materials, mat);
    realv c[4];
    clshade_light(px, py, pz, nx, ny, nz, &m, LIGHTING_ARGS, tile_lights, begin, end, c);
#if VW == 1
    const int lit_v = lit[0];
#else
#define CLSHADE_LIT_LANE(j, l) l[j]
    const intv lit_v = (intv)(CLSHADE_LANES(CLSHADE_LIT_LANE, lit)) != 0;
#undef CLSHADE_LIT_LANE
#endif
    /* background lanes take the background colour */
    clshade_store_rgba(color + 4 * base, lit_v ? c[0] : RV(bg_r), lit_v ? c[1] : RV(bg_g),
                       lit_v ? c[2] : RV(bg_b), lit_v ? c[3] : RV(bg_a));
}

/* parameters: clshade/abi.py KERNELS['shade_pixels'] (n_pixels, position, normal,
 * material, bg_r .. bg_a, LIGHTING_PARAMS, image_width, tiles_x, tile_offsets,
 * tile_lights, color) */
__kernel void shade_pixels(SHADE_PIXELS_PARAMS)
{
    const size_t n = (size_t)n_pixels;
    size_t base;
    int mat[VW], lit[VW];
    if (!clshade_begin_pixels(n, material, bg_r, bg_g, bg_b, bg_a, color, &base, mat, lit)) return;
    clshade_shade_lanes(base, mat, lit, LOADV(position, base), LOADV(position, n + base),
                        LOADV(position, 2 * n + base), LOADV(normal, base), LOADV(normal, n + base),
                        LOADV(normal, 2 * n + base), bg_r, bg_g, bg_b, bg_a, LIGHTING_ARGS,
                        image_width, tiles_x, tile_offsets, tile_lights, color);
}

/* (b0 v[c0 + k] + b1 v[c1 + k]) + b2 v[c2 + k] per lane, for k = 0, 1, 2:
 * the host's operations (clshade/raster.py, _interpolate_at; each rounded:
 * contraction is off here), the corners' values gathered lane by lane
 * (c*: 3 * vertex id). */
CLSHADE_INLINE void clshade_interpolate3(__global const real *v, const int *c0, const int *c1, const int *c2,
                                         realv b0, realv b1, realv b2, realv *out)
{
#pragma OPENCL FP_CONTRACT OFF
    CLSHADE_UNROLL
    for (int k = 0; k < 3; ++k) {
        real a0[VW], a1[VW], a2[VW];
        CLSHADE_UNROLL
        for (int j = 0; j < VW; ++j) {
            a0[j] = v[c0[j] + k];
            a1[j] = v[c1[j] + k];
            a2[j] = v[c2[j] + k];
        }
#if VW == 1
        const realv v0 = a0[0], v1 = a1[0], v2 = a2[0];
#else
#define CLSHADE_ELEMENT(j, q) q[j]
        const realv v0 = (realv)(CLSHADE_LANES(CLSHADE_ELEMENT, a0));
        const realv v1 = (realv)(CLSHADE_LANES(CLSHADE_ELEMENT, a1));
        const realv v2 = (realv)(CLSHADE_LANES(CLSHADE_ELEMENT, a2));
#undef CLSHADE_ELEMENT
#endif
        const realv p0 = b0 * v0, p1 = b1 * v1, p2 = b2 * v2;
        out[k] = (p0 + p1) + p2;
    }
}

/* parameters: clshade/abi.py KERNELS['shade_barycentrics'] (n_pixels, face_id,
 * bary, faces, vertex_position, vertex_normal, material, bg_r .. bg_a,
 * LIGHTING_PARAMS, image_width, tiles_x, tile_offsets, tile_lights, color) */
__kernel void shade_barycentrics(SHADE_BARYCENTRICS_PARAMS)
{
    const size_t n = (size_t)n_pixels;
    size_t base;
    int mat[VW], lit[VW];
    if (!clshade_begin_pixels(n, material, bg_r, bg_g, bg_b, bg_a, color, &base, mat, lit)) return;
    /* the corners of each lane's face; background lanes read face 0 (their
     * colour is replaced).  int offsets: the host keeps 3 * n_faces and
     * 3 * n_vertices below 2^31 */
    int c0[VW], c1[VW], c2[VW];
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) {
        const int f = face_id[base + j];
        const int face = f >= 0 ? f : 0;
        c0[j] = 3 * faces[3 * face];
        c1[j] = 3 * faces[3 * face + 1];
        c2[j] = 3 * faces[3 * face + 2];
    }
    const realv b0 = LOADV(bary, base), b1 = LOADV(bary, n + base), b2 = LOADV(bary, 2 * n + base);
    realv p[3], q[3];
    clshade_interpolate3(vertex_position, c0, c1, c2, b0, b1, b2, p);
    clshade_interpolate3(vertex_normal, c0, c1, c2, b0, b1, b2, q);
    clshade_shade_lanes(base, mat, lit, p[0], p[1], p[2], q[0], q[1], q[2], bg_r, bg_g, bg_b, bg_a,
                        LIGHTING_ARGS, image_width, tiles_x, tile_offsets, tile_lights, color);
}
