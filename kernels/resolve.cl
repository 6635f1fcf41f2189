/* resolve.cl: the antialiasing resolve, a box filter over each pixel's samples.
 *
 * The frame was shaded at factor x factor samples per pixel on an ordered
 * grid (clshade/antialias.py): the sample image is (height * factor) rows of
 * (width * factor) RGBA samples.  Each work-item averages one pixel's
 * factor x factor block into the width x height colour image.
 *
 * Options: CLSHADE_DOUBLE (real = double).  Launch n_pixels = width * height
 * work-items or more (the excess returns).
 */
#include "real.h"

/* parameters: clshade/abi.py KERNELS['resolve_samples'] (n_pixels, width,
 * factor, samples: (height * factor) * (width * factor) * 4, color: n_pixels * 4) */
__kernel void resolve_samples(RESOLVE_SAMPLES_PARAMS)
{
    const size_t i = get_global_id(0);
    if (i >= (size_t)n_pixels) return;
    const size_t x = i % (size_t)width, y = i / (size_t)width;
    const size_t k = (size_t)factor, row = (size_t)width * k;
    real r = 0, g = 0, b = 0, a = 0;
    for (size_t dy = 0; dy < k; ++dy) {
        __global const real *p = samples + 4 * ((y * k + dy) * row + x * k);
        for (size_t dx = 0; dx < k; ++dx, p += 4) {
            r += p[0]; g += p[1]; b += p[2]; a += p[3];
        }
    }
    const real w = (real)1 / (real)(k * k);
    __global real *out = color + 4 * i;
    out[0] = r * w; out[1] = g * w; out[2] = b * w; out[3] = a * w;
}
