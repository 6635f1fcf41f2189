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
 * perspective-correct barycentrics (3 planes of n_pixels reals, used where
 * covered only: elsewhere they may hold anything), with the
 * mesh's eye-space vertex positions and normals (8 reals per vertex: see
 * clshade_corner_components).  It interpolates each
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
/* the colour image, written once: streaming stores where the target asks (lighting.h) */
#define CLSHADE_IMAGE_OUTPUT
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
#ifdef CLSHADE_ONE_MATERIAL
        mat[j] = 0;                 /* the plane is face_id: covered pixels have material 0 */
#else
        mat[j] = m > 0 ? m : 0;     /* background pixels are lit as material 0, then replaced */
#endif
    }
    if (!any_lit)
        clshade_store_rgba(color + 4 * *base, RV(bg_r), RV(bg_g), RV(bg_b), RV(bg_a));
    return any_lit;
}

#if VW > 1
/* The lanes that are covered (lit[j] != 0, from clshade_begin_pixels) as a mask vector. */
CLSHADE_INLINE intv clshade_lit_lanes(const int *lit)
{
#define CLSHADE_LIT_LANE(j, l) l[j]
    return (intv)(CLSHADE_LANES(CLSHADE_LIT_LANE, lit)) != 0;
#undef CLSHADE_LIT_LANE
}
#endif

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
    const intv lit_v = clshade_lit_lanes(lit);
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

/* Vertex records: 8 reals per vertex, eye-space position x y z, normal
 * x y z, two zeros (clshade.geometry.SceneGeometry.vertex_records).  A
 * lane's corner is one 8-real load; the VW lanes' records are then
 * transposed into the six VW-wide component vectors with shuffles, where
 * gathering each component lane by lane took a scalar load and an insert
 * per value (18 of each per lane: most of the kernel's instructions). */
#ifdef CLSHADE_DOUBLE
typedef double8 real8;
#else
typedef float8 real8;
#endif

#if defined(CLSHADE_PORTABLE)
#define CLSHADE_LOAD8(p) vload8(0, (p))
#else
/* element loads, which LLVM merges into one vector load (PoCL 3.0's vload8
 * is an out-of-line call: see LOADV) */
#define CLSHADE_LOAD8(p) ((real8)((p)[0], (p)[1], (p)[2], (p)[3], (p)[4], (p)[5], (p)[6], (p)[7]))
#endif

#if VW == 16 || VW == 8
/* One stage of the transpose of 8 rows (VW = 8: a row is one lane's record;
 * VW = 16: lanes j and j + 8 side by side, each half transposed on its own):
 * rows j and j ^ B exchange their B x B blocks off the diagonal.  After the
 * stages B = 4, 2, 1, row k holds component k of every lane.  Masks: element
 * p of the result from element m of (x, y) (m < VW: x[m], else y[m - VW]). */
#if VW == 16
#define CLSHADE_T4_LO 0, 1, 2, 3, 16, 17, 18, 19, 8, 9, 10, 11, 24, 25, 26, 27
#define CLSHADE_T4_HI 4, 5, 6, 7, 20, 21, 22, 23, 12, 13, 14, 15, 28, 29, 30, 31
#define CLSHADE_T2_LO 0, 1, 16, 17, 4, 5, 20, 21, 8, 9, 24, 25, 12, 13, 28, 29
#define CLSHADE_T2_HI 2, 3, 18, 19, 6, 7, 22, 23, 10, 11, 26, 27, 14, 15, 30, 31
#define CLSHADE_T1_LO 0, 16, 2, 18, 4, 20, 6, 22, 8, 24, 10, 26, 12, 28, 14, 30
#define CLSHADE_T1_HI 1, 17, 3, 19, 5, 21, 7, 23, 9, 25, 11, 27, 13, 29, 15, 31
#else
#define CLSHADE_T4_LO 0, 1, 2, 3, 8, 9, 10, 11
#define CLSHADE_T4_HI 4, 5, 6, 7, 12, 13, 14, 15
#define CLSHADE_T2_LO 0, 1, 8, 9, 4, 5, 12, 13
#define CLSHADE_T2_HI 2, 3, 10, 11, 6, 7, 14, 15
#define CLSHADE_T1_LO 0, 8, 2, 10, 4, 12, 6, 14
#define CLSHADE_T1_HI 1, 9, 3, 11, 5, 13, 7, 15
#endif
#if !defined(CLSHADE_PORTABLE) && defined(__clang__)
/* the PoCL 3.0 path: one shufflevector instruction in LLVM's IR (clang's
 * builtin; PoCL 3.0's library functions are out-of-line calls, see LOADV) */
#define CLSHADE_SHUFFLE(x, y, ...) __builtin_shufflevector((x), (y), __VA_ARGS__)
#else
/* the portable path: OpenCL's shuffle2, whose mask has unsigned elements as
 * wide as the data's */
#ifdef CLSHADE_DOUBLE
#define CLSHADE_MASKV CLSHADE_CAT(ulong, VW)
#else
#define CLSHADE_MASKV CLSHADE_CAT(uint, VW)
#endif
#define CLSHADE_SHUFFLE(x, y, ...) shuffle2((x), (y), (CLSHADE_MASKV)(__VA_ARGS__))
#endif
#define CLSHADE_TSTAGE(u, B, j) do {                                      \
        const realv x_ = u[j], y_ = u[(j) ^ (B)];                          \
        u[j] = CLSHADE_SHUFFLE(x_, y_, CLSHADE_T##B##_LO);                 \
        u[(j) ^ (B)] = CLSHADE_SHUFFLE(x_, y_, CLSHADE_T##B##_HI);         \
    } while (0)
#endif

/* The six component vectors (position x y z, normal x y z) of the records
 * of vertices ids[0 .. VW-1]. */
CLSHADE_INLINE void clshade_corner_components(__global const real *records, const int *ids, realv *u)
{
    real8 r[VW];
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j)
        r[j] = CLSHADE_LOAD8(records + 8 * (size_t)ids[j]);
#if VW == 16 || VW == 8
    realv t[8];
    CLSHADE_UNROLL
    for (int j = 0; j < 8; ++j)
#if VW == 16
        t[j] = CLSHADE_SHUFFLE(r[j], r[j + 8], 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
#else
        t[j] = r[j];
#endif
    CLSHADE_TSTAGE(t, 4, 0); CLSHADE_TSTAGE(t, 4, 1); CLSHADE_TSTAGE(t, 4, 2); CLSHADE_TSTAGE(t, 4, 3);
    CLSHADE_TSTAGE(t, 2, 0); CLSHADE_TSTAGE(t, 2, 1); CLSHADE_TSTAGE(t, 2, 4); CLSHADE_TSTAGE(t, 2, 5);
    CLSHADE_TSTAGE(t, 1, 0); CLSHADE_TSTAGE(t, 1, 2); CLSHADE_TSTAGE(t, 1, 4); CLSHADE_TSTAGE(t, 1, 6);
    CLSHADE_UNROLL
    for (int k = 0; k < 6; ++k)
        u[k] = t[k];
#elif VW == 4
#define CLSHADE_FIELD(j, k) r[j].s##k
    u[0] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 0));
    u[1] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 1));
    u[2] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 2));
    u[3] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 3));
    u[4] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 4));
    u[5] = (realv)(CLSHADE_LANES(CLSHADE_FIELD, 5));
#undef CLSHADE_FIELD
#else
    u[0] = r[0].s0; u[1] = r[0].s1; u[2] = r[0].s2;
    u[3] = r[0].s3; u[4] = r[0].s4; u[5] = r[0].s5;
#endif
}

/* Position p[3] and normal q[3] interpolated from the corners' records
 * (v0, v1, v2: each lane's corner vertex ids), (b0 v0 + b1 v1) + b2 v2 per
 * component, each operation rounded: the host's operations
 * (clshade/raster.py, _interpolate_at; contraction is off here). */
CLSHADE_INLINE void clshade_interpolate_records(__global const real *records, const int *v0, const int *v1,
                                                const int *v2, realv b0, realv b1, realv b2, realv *p, realv *q)
{
#pragma OPENCL FP_CONTRACT OFF
    realv u0[6], u1[6], u2[6];
    clshade_corner_components(records, v0, u0);
    clshade_corner_components(records, v1, u1);
    clshade_corner_components(records, v2, u2);
    CLSHADE_UNROLL
    for (int k = 0; k < 3; ++k) {
        const realv a0 = b0 * u0[k], a1 = b1 * u1[k], a2 = b2 * u2[k];
        p[k] = (a0 + a1) + a2;
        const realv n0 = b0 * u0[k + 3], n1 = b1 * u1[k + 3], n2 = b2 * u2[k + 3];
        q[k] = (n0 + n1) + n2;
    }
}

/* parameters: clshade/abi.py KERNELS['shade_barycentrics'] (n_pixels, face_id,
 * bary, faces, vertex_records, material, bg_r .. bg_a,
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
        c0[j] = faces[3 * face];
        c1[j] = faces[3 * face + 1];
        c2[j] = faces[3 * face + 2];
    }
    realv b0 = LOADV(bary, base), b1 = LOADV(bary, n + base), b2 = LOADV(bary, 2 * n + base);
#if VW > 1
    /* background lanes' barycentrics are whatever the planes held there (the
     * rasterizer leaves them unwritten): zeros instead, so that those lanes,
     * whose colour is replaced, compute on ordinary numbers (no NaN or
     * denormal operands) */
    const intv covered = clshade_lit_lanes(lit);
    b0 = covered ? b0 : RV(0); b1 = covered ? b1 : RV(0); b2 = covered ? b2 : RV(0);
#endif
    realv p[3], q[3];
    clshade_interpolate_records(vertex_records, c0, c1, c2, b0, b1, b2, p, q);
    clshade_shade_lanes(base, mat, lit, p[0], p[1], p[2], q[0], q[1], q[2], bg_r, bg_g, bg_b, bg_a,
                        LIGHTING_ARGS, image_width, tiles_x, tile_offsets, tile_lights, color);
}
