/* outline.cl: toon outlines found in the G-buffer, drawn over the shaded colour.
 *
 * One work-item per pixel.  A covered pixel p is an outline pixel when, for
 * some k in 1 .. line_width, a pixel q = p + k * (+-1, 0) or p + k * (0, +-1)
 * inside the image shows
 *
 *   silhouette (OUTLINE_SILHOUETTE in flags), where p is the nearer side:
 *     - nothing (q empty), or
 *     - another object (material_id differs) and z_p <= z_q, or
 *     - another face of the same object lying behind p by a depth jump:
 *       z_q - z_p > depth_threshold * k * z_p
 *     (z: distance along the view axis, made from the window depth with the
 *     projection's third and fourth rows: the threshold scales with depth,
 *     so a jump means the same at any distance);
 *   crease (OUTLINE_CREASE in flags), on one side only (q at +k), so that a
 *   line of width 1 is one pixel wide:
 *     - another face of the same object with no depth jump, whose normal
 *       turns from p's by more than the normal threshold:
 *       dot(n_p, n_q) < cos_normal (n: the faces' unit eye-space normals,
 *       looked up by face id, so every shading mode gets the same lines).
 *
 * Outline pixels get rgb = a * outline_rgb + (1 - a) * rgb and
 * alpha = a + (1 - a) * alpha, with a = outline_a.  Empty pixels are never
 * drawn on: the lines lie inside the silhouettes.  Only the colour is
 * written, and only the G-buffer is read, so it runs in place after shading.
 *
 * Options: CLSHADE_DOUBLE (real = double).
 */
#include "real.h"

#define OUTLINE_SILHOUETTE 1
#define OUTLINE_CREASE 2

/* distance along -z of window depth d (in [0, 1]): invert
 * z_ndc = (p22 z + p23) / (p32 z + p33) with z_ndc = 2 d - 1 */
static real view_distance(const real d, const real p22, const real p23, const real p32, const real p33)
{
    const real zn = (real)2 * d - (real)1;
    return -(p23 - zn * p33) / (zn * p32 - p22);
}

/* parameters: clshade/abi.py KERNELS['outline'] */
__kernel void outline(OUTLINE_PARAMS)
{
    const int i = (int)get_global_id(0);
    if (i >= image_width * image_height) return;
    const int fp = face_id[i];
    if (fp < 0) return;
    const int x = i % image_width, y = i / image_width;
    const int mp = material_id[i];
    const real zp = view_distance(depth[i], p22, p23, p32, p33);
    const real npx = face_normal[3 * fp], npy = face_normal[3 * fp + 1], npz = face_normal[3 * fp + 2];
    int hit = 0;
    for (int k = 1; k <= line_width && !hit; ++k) {
        for (int dir = 0; dir < 4 && !hit; ++dir) {
            const int dx = dir == 0 ? k : dir == 1 ? -k : 0;
            const int dy = dir == 2 ? k : dir == 3 ? -k : 0;
            const int qx = x + dx, qy = y + dy;
            if (qx < 0 || qy < 0 || qx >= image_width || qy >= image_height) continue;
            const int j = qy * image_width + qx;
            const int fq = face_id[j];
            if (fq == fp) continue;
            if (fq < 0) { hit = flags & OUTLINE_SILHOUETTE; continue; }
            const real zq = view_distance(depth[j], p22, p23, p32, p33);
            const real jump = depth_threshold * (real)k * zp;
            if (material_id[j] != mp) { hit = (flags & OUTLINE_SILHOUETTE) && zp <= zq; continue; }
            if (zq - zp > jump) { hit = flags & OUTLINE_SILHOUETTE; continue; }
            if ((flags & OUTLINE_CREASE) && (dx > 0 || dy > 0) && zp - zq <= jump) {
                const real c = npx * face_normal[3 * fq] + npy * face_normal[3 * fq + 1]
                               + npz * face_normal[3 * fq + 2];
                hit = c < cos_normal;
            }
        }
    }
    if (!hit) return;
    const real a = outline_a;
    __global real *c = color + 4 * (size_t)i;
    c[0] = a * outline_r + ((real)1 - a) * c[0];
    c[1] = a * outline_g + ((real)1 - a) * c[1];
    c[2] = a * outline_b + ((real)1 - a) * c[2];
    c[3] = a + ((real)1 - a) * c[3];
}
