/* shade_pixels.cl: per-pixel lighting over a G-buffer (Phong shading, toon).
 *
 * The G-buffer arrives as planes (structure of arrays): position and normal
 * are 3 * n_pixels reals (x plane, then y, then z), eye space; material holds
 * the material index per pixel, -1 where no surface covers the pixel.  Output
 * is RGBA interleaved, n_pixels * 4 reals: the frame's colour image.
 *
 * Each work-item shades VW consecutive pixels (lighting.h); launch
 * ceil(n_pixels / VW) work-items or more: the last ones shift back to end at
 * the last pixel (rewriting a few pixels with identical values), so nothing
 * is read or written out of bounds and no branch is needed.  Needs
 * n_pixels >= VW.
 *
 * With TILED, the range-limited lights (extra_lights) are culled per screen
 * tile of TILE_SIZE x TILE_SIZE pixels on the host: tile t's lights are
 * tile_lights[tile_offsets[t] .. tile_offsets[t + 1]).  A work-item's VW
 * pixels must then lie in one tile (the host uses VW = 1 unless the image
 * width is a multiple of VW).
 */
#include "lighting.h"

#ifndef TILE_SIZE
#define TILE_SIZE 16
#endif

__kernel void shade_pixels(const int n_pixels,
                           __global const real *position,
                           __global const real *normal,
                           __global const int *material,
                           const real bg_r, const real bg_g,
                           const real bg_b, const real bg_a,
                           LIGHTING_PARAMS,
                           const int image_width,        /* pixels per row (TILED) */
                           const int tiles_x,            /* tiles per row (TILED) */
                           __global const int *tile_offsets,
                           __global const int *tile_lights,
                           __global real *color)
{
    const size_t n = (size_t)n_pixels;
    size_t base = get_global_id(0) * VW;
    base = base + VW <= n ? base : n - VW;
    int mat[VW], lit[VW];
    for (int j = 0; j < VW; ++j) {
        const int m = material[base + j];
        lit[j] = m >= 0;
        mat[j] = m > 0 ? m : 0;     /* background pixels are lit as material 0, then replaced */
    }
    int begin = 0, end = 0;
#ifdef TILED
    const int x = (int)(base % (size_t)image_width), y = (int)(base / (size_t)image_width);
    const int tile = (y / TILE_SIZE) * tiles_x + x / TILE_SIZE;
    begin = tile_offsets[tile];
    end = tile_offsets[tile + 1];
#endif
    const clshade_material m = clshade_load_material(materials, mat);
    realv c[4];
    clshade_light(LOADV(position, base), LOADV(position, n + base), LOADV(position, 2 * n + base),
                  LOADV(normal, base), LOADV(normal, n + base), LOADV(normal, 2 * n + base),
                  &m, LIGHTING_ARGS, tile_lights, begin, end, c);
    __global real *out = color + 4 * base;
#if VW == 1
    const real bg[4] = {bg_r, bg_g, bg_b, bg_a};
    for (int k = 0; k < 4; ++k) out[k] = lit[0] ? c[k] : bg[k];
#else
    /* background lanes take the background colour; then interleave the four
     * channel vectors into RGBA RGBA ... and store them as two 16-wide vectors */
    const intv lit_v = (intv)(lit[0], lit[1], lit[2], lit[3], lit[4], lit[5], lit[6], lit[7]) != 0;
    const realv r = lit_v ? c[0] : RV(bg_r), g = lit_v ? c[1] : RV(bg_g);
    const realv b = lit_v ? c[2] : RV(bg_b), a = lit_v ? c[3] : RV(bg_a);
    const realv rg_lo = shuffle2(r, g, (uint8)(0, 8, 1, 9, 2, 10, 3, 11));
    const realv rg_hi = shuffle2(r, g, (uint8)(4, 12, 5, 13, 6, 14, 7, 15));
    const realv ba_lo = shuffle2(b, a, (uint8)(0, 8, 1, 9, 2, 10, 3, 11));
    const realv ba_hi = shuffle2(b, a, (uint8)(4, 12, 5, 13, 6, 14, 7, 15));
    const uint16 mix = (uint16)(0, 1, 8, 9, 2, 3, 10, 11, 4, 5, 12, 13, 6, 7, 14, 15);
    vstore16(shuffle2(rg_lo, ba_lo, mix), 0, out);
    vstore16(shuffle2(rg_hi, ba_hi, mix), 0, out + 16);
#endif
}
