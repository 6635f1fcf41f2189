/* shade_pixels.cl: per-pixel lighting over a G-buffer (Phong shading, toon).
 *
 * The G-buffer arrives as planes (structure of arrays): position and normal
 * are 3 * n_pixels reals (x plane, then y, then z), eye space; material holds
 * the material index per pixel, -1 where no surface covers the pixel.  Output
 * is RGBA interleaved, n_pixels * 4 reals: the frame's colour image (the
 * buffer holds 4 reals for every work-item of the launch, which may be more).
 *
 * With TILED, the range-limited lights (extra_lights) are culled per screen
 * tile of TILE_SIZE x TILE_SIZE pixels on the host: tile t's lights are
 * tile_lights[tile_offsets[t] .. tile_offsets[t + 1]).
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
    /* Branch-free on purpose (PoCL vectorises only if-convertible code): the
     * global size may exceed n_pixels, reads are clamped and color has room
     * for every work-item; background pixels are lit as material 0 and then
     * replaced by the background colour. */
    const size_t gid = get_global_id(0);
    const size_t n = (size_t)n_pixels;
    const size_t i = gid < n ? gid : n - 1;
    const int mat = material[i];
    int begin = 0, end = 0;
#ifdef TILED
    const int x = (int)(i % (size_t)image_width), y = (int)(i / (size_t)image_width);
    const int tile = (y / TILE_SIZE) * tiles_x + x / TILE_SIZE;
    begin = tile_offsets[tile];
    end = tile_offsets[tile + 1];
#endif
    real c[4];
    clshade_light(position[i], position[n + i], position[2 * n + i],
                  normal[i], normal[n + i], normal[2 * n + i],
                  mat > 0 ? mat : 0, LIGHTING_ARGS, tile_lights, begin, end, c);
    const int bg = mat < 0;
    color[4 * gid + 0] = bg ? bg_r : c[0];
    color[4 * gid + 1] = bg ? bg_g : c[1];
    color[4 * gid + 2] = bg ? bg_b : c[2];
    color[4 * gid + 3] = bg ? bg_a : c[3];
}
