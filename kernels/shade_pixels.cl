/* shade_pixels.cl: per-pixel lighting over a G-buffer (Phong shading, toon).
 *
 * The G-buffer arrives as planes (structure of arrays): position and normal
 * are 3 * n_pixels reals (x plane, then y, then z), eye space; material holds
 * the material index per pixel, -1 where no surface covers the pixel.  Output
 * is RGBA interleaved, n_pixels * 4 reals: the frame's colour image.
 */
#include "lighting.h"

__kernel void shade_pixels(const int n_pixels,
                           __global const real *position,
                           __global const real *normal,
                           __global const int *material,
                           const real bg_r, const real bg_g,
                           const real bg_b, const real bg_a,
                           LIGHTING_PARAMS,
                           __global real *color)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const size_t n = (size_t)n_pixels;
    const int mat = material[i];
    real c[4] = {bg_r, bg_g, bg_b, bg_a};
    if (mat >= 0) {    /* background pixels are not lit */
        clshade_light(position[i], position[n + i], position[2 * n + i],
                      normal[i], normal[n + i], normal[2 * n + i],
                      mat, LIGHTING_ARGS, c);
    }
    color[4 * i + 0] = c[0];
    color[4 * i + 1] = c[1];
    color[4 * i + 2] = c[2];
    color[4 * i + 3] = c[3];
}
