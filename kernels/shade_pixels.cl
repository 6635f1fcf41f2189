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
 * is read or written out of bounds.  Needs n_pixels >= VW.  A work-item
 * whose pixels are all background stores the background colour and stops.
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

/* parameters: clshade/abi.py KERNELS['shade_pixels'] (n_pixels, position, normal,
 * material, bg_r .. bg_a, LIGHTING_PARAMS, image_width, tiles_x, tile_offsets,
 * tile_lights, color) */
__kernel void shade_pixels(SHADE_PIXELS_PARAMS)
{
    const size_t n = (size_t)n_pixels;
    /* fewer points than one work-item's VW (n = 0 included): n - VW below would wrap */
    if (n < (size_t)VW) return;
    size_t base = get_global_id(0) * VW;
    base = base + VW <= n ? base : n - VW;
    int mat[VW], lit[VW], any_lit = 0;
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) {
        const int m = material[base + j];
        lit[j] = m >= 0;
        any_lit |= lit[j];
        mat[j] = m > 0 ? m : 0;     /* background pixels are lit as material 0, then replaced */
    }
    if (!any_lit) {                 /* only background: not shaded (a uniform branch per work-item) */
        clshade_store_rgba(color + 4 * base, RV(bg_r), RV(bg_g), RV(bg_b), RV(bg_a));
        return;
    }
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
    clshade_light(LOADV(position, base), LOADV(position, n + base), LOADV(position, 2 * n + base),
                  LOADV(normal, base), LOADV(normal, n + base), LOADV(normal, 2 * n + base),
                  &m, LIGHTING_ARGS, tile_lights, begin, end, c);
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
