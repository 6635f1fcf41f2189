/* shadow.h: shadow-map lookups, included by lighting.h only under SHADOWS.
 *
 * A scene without shadow-casting lights never compiles this file, so its
 * kernel is the variant it was before shadows existed.  With SHADOWS, every
 * light of the main light loops goes through clshade_shadowed_term(): the
 * light's own term (clshade_light_term, the one lighting function) is
 * computed as always, and its diffuse and specular parts are scaled by the
 * visibility of the point from the light; its ambient is kept.  Lights whose
 * shadow record has size 0 cast no shadows and add their term unchanged.
 * Flat, Gouraud, Phong and toon call this where they call the light: per
 * face centroid, per vertex, per pixel.
 *
 * The maps come from the host (clshade/shadows.py): per texel, the depth
 * along the map's axis of the nearest surface (both sides of every face).
 * A point p (eye space) goes through its face's matrix (clshade/abi.py's
 * SHADOW record) to (x, y, depth, w); the texel is the one holding
 * (x / w, y / w), and p is lit by a texel when
 *
 *   depth - bias <= map depth,
 *   bias = texel(depth) * (SHADOW_BIAS_CONST + SHADOW_BIAS_SLOPE * (radius + 1) * min(tan(theta), SHADOW_MAX_SLOPE))
 *
 * with texel(d) = texel[0] + texel[1] * d the world size of one texel at that
 * depth (perspective maps grow with d, orthographic ones do not) and
 * cos(theta) = N.L: a surface tilted by theta changes depth by up to tan(theta)
 * per unit of distance across the texel, and a PCF sample radius texels away
 * by (radius + 1) of them (docs/design.md, "Shadows").  The visibility is
 * the fraction of the (2 radius + 1)^2 texels around p's that light it
 * (radius 0: one texel).  Points outside the map, or behind the map's eye
 * (w <= 0), are lit: a spot's map covers its cone, a cube map every
 * direction, and a directional map every visible object.  Cube faces are
 * picked by the largest world-space component of p - light (ties: x, then
 * y, then z); each face's map reaches a few texels past its 90 degrees, so
 * PCF samples near a seam stay on the chosen face.
 *
 * Where the record's bounds field is k > 0, each face's map is followed by
 * the least and greatest texel of every 2^k x 2^k block widened by the
 * widest filter's radius (clshade/shadows.py, BOUNDS_SHIFT): every tap of a
 * point whose biased depth z is at most the least lights it (visibility 1,
 * as (2r + 1)^2 lit taps give), none when z is beyond the greatest (0), so
 * the taps are read only for points between: the same visibility, bit for
 * bit, from two reads instead of (2r + 1)^2 for most points.
 */
#ifndef CLSHADE_SHADOW_H
#define CLSHADE_SHADOW_H

#define SHADOW_BIAS_CONST ((real)CLSHADE_SHADOW_BIAS_CONST)
#define SHADOW_BIAS_SLOPE ((real)CLSHADE_SHADOW_BIAS_SLOPE)
#define SHADOW_MAX_SLOPE ((real)CLSHADE_SHADOW_MAX_SLOPE)

#ifdef R_SQRT1
#define S_SQRT(x) R_SQRT1(x)
#define S_FABS(x) R_FABS1(x)
#else
#define S_SQRT(x) sqrt(x)
#define S_FABS(x) fabs(x)
#endif

/* Visibility in [0, 1] of one eye-space point from the light of shadow
 * record rec; ndotl = N.L (<= 0: the light adds nothing there, so no lookup). */
CLSHADE_INLINE real clshade_shadow1(real px, real py, real pz, real ndotl,
                                    __global const real *rec, __global const real *maps)
{
    if (!(ndotl > (real)0)) return (real)1;
    const int size = (int)rec[SHADOW_SIZE];
    int face = 0;
    if (rec[SHADOW_FACES] > (real)1) {
        const real dx = px - rec[SHADOW_CENTRE], dy = py - rec[SHADOW_CENTRE + 1], dz = pz - rec[SHADOW_CENTRE + 2];
        __global const real *R = rec + SHADOW_TO_WORLD;
        const real wx = R[0] * dx + R[1] * dy + R[2] * dz;
        const real wy = R[3] * dx + R[4] * dy + R[5] * dz;
        const real wz = R[6] * dx + R[7] * dy + R[8] * dz;
        const real ax = S_FABS(wx), ay = S_FABS(wy), az = S_FABS(wz);
        face = (ax >= ay && ax >= az) ? (wx >= (real)0 ? 0 : 1)
             : (ay >= az ? (wy >= (real)0 ? 2 : 3) : (wz >= (real)0 ? 4 : 5));
    }
    __global const real *M = rec + SHADOW_MATRIX + 16 * face;
    const real cx = M[0] * px + M[1] * py + M[2] * pz + M[3];
    const real cy = M[4] * px + M[5] * py + M[6] * pz + M[7];
    const real depth = M[8] * px + M[9] * py + M[10] * pz + M[11];
    const real w = M[12] * px + M[13] * py + M[14] * pz + M[15];
    if (!(w > GEOM_EPS)) return (real)1;                 /* behind the map's eye */
    const real u = cx / w, v = cy / w;
    if (!(u >= (real)-1 && u <= (real)1 && v >= (real)-1 && v <= (real)1)) return (real)1;   /* off the map */
    const real half_size = (real)0.5 * (real)size;
    /* (u + 1) * half >= 0, so truncation is floor; u = 1 lands on the last texel */
    const int tx = min((int)((u + (real)1) * half_size), size - 1);
    const int ty = min((int)(((real)1 - v) * half_size), size - 1);

    const real c = ndotl < (real)1 ? ndotl : (real)1;
    const real s = S_SQRT((real)1 - c * c);
    const real tan_theta = s / (c > (real)1 / SHADOW_MAX_SLOPE ? c : (real)1 / SHADOW_MAX_SLOPE);   /* <= MAX_SLOPE */
    const int r = (int)rec[SHADOW_RADIUS];
    const real texel = rec[SHADOW_TEXEL] + rec[SHADOW_TEXEL + 1] * depth;
    const real z = depth - texel * (SHADOW_BIAS_CONST + SHADOW_BIAS_SLOPE * (real)(r + 1) * tan_theta);

    __global const real *first = maps + (size_t)rec[SHADOW_OFFSET] * 256;
    const int bshift = (int)rec[SHADOW_BOUNDS];
    if (bshift > 0) {           /* the block's bounds decide when every tap agrees */
        const int n = size >> bshift;
        __global const real *b = first + (size_t)rec[SHADOW_FACES] * (size_t)size * (size_t)size
                               + 2 * (size_t)((face * n + (ty >> bshift)) * n + (tx >> bshift));
        if (z <= b[0]) return (real)1;
        if (z > b[1]) return (real)0;
    }
    __global const real *map = first + (size_t)face * (size_t)size * (size_t)size;
    int lit = 0;
    for (int j = -r; j <= r; ++j) {
        const int row = clamp(ty + j, 0, size - 1);
        __global const real *line = map + (size_t)row * (size_t)size;
        for (int i = -r; i <= r; ++i)
            lit += z <= line[clamp(tx + i, 0, size - 1)];
    }
    return (real)lit / (real)((2 * r + 1) * (2 * r + 1));
}

#if VW > 1 && !defined(CLSHADE_DOUBLE)
/* intv of a realv, truncated (clang's vector conversion where there is clang,
 * both paths, as lighting.h's TO_INTV: PoCL 3.0's convert_intN is an
 * out-of-line call, and on some AVX-512 CPUs one its compiler aborts on) */
#if defined(__clang__)
#define S_TO_INT(x) __builtin_convertvector((x), intv)
#define S_TO_REAL(x) __builtin_convertvector((x), realv)
#else
#define S_TO_INT(x) CLSHADE_CAT(convert_int, VW)(x)
#define S_TO_REAL(x) CLSHADE_CAT(convert_float, VW)(x)
#endif
/* p[index] for VW indices (lane j: index lane j) */
#define CLSHADE_SHADOW_LANE(j, a) p[CLSHADE_S##j(a)]
CLSHADE_INLINE realv clshade_gather(__global const real *p, intv idx)
{
    return (realv)(CLSHADE_LANES(CLSHADE_SHADOW_LANE, idx));
}
/* any(x) for an intv: whether some lane has its sign bit set, as ORs of its
 * halves (swizzles, no library call: PoCL 3.0's any() is one, from the
 * kernel library it builds for the host's extensions, which on some AVX-512
 * CPUs leaves a 16-point program with no kernels; see S_TO_INT) */
#if VW == 16
CLSHADE_INLINE int clshade_any(int16 x) { const int8 a = x.lo | x.hi; const int4 b = a.lo | a.hi;
                                          const int2 c = b.lo | b.hi; return (c.x | c.y) < 0; }
#elif VW == 8
CLSHADE_INLINE int clshade_any(int8 x) { const int4 b = x.lo | x.hi; const int2 c = b.lo | b.hi;
                                         return (c.x | c.y) < 0; }
#elif VW == 4
CLSHADE_INLINE int clshade_any(int4 x) { const int2 c = x.lo | x.hi; return (c.x | c.y) < 0; }
#else
CLSHADE_INLINE int clshade_any(int2 x) { return (x.x | x.y) < 0; }
#endif
/* integer min and clamp to [0, hi] as selects (library calls on PoCL 3.0) */
#define S_IMIN(a, b) ((a) < (b) ? (a) : (intv)(b))
#define S_ICLAMP(a, hi) S_IMIN(((a) > 0 ? (a) : (intv)0), hi)

/* clshade_shadow1 for VW points of a one-face map (spot, directional), with
 * every step but the texel loads as VW-wide operations: the same operations
 * per lane, so the same visibility bit for bit. */
CLSHADE_INLINE realv clshade_shadow_flat(realv px, realv py, realv pz, realv ndotl,
                                         __global const real *rec, __global const real *maps)
{
    const int size = (int)rec[SHADOW_SIZE];
    __global const real *M = rec + SHADOW_MATRIX;
    const realv cx = M[0] * px + M[1] * py + M[2] * pz + M[3];
    const realv cy = M[4] * px + M[5] * py + M[6] * pz + M[7];
    const realv depth = M[8] * px + M[9] * py + M[10] * pz + M[11];
    const realv w = M[12] * px + M[13] * py + M[14] * pz + M[15];
    const realv ws = SEL(w > GEOM_EPS, w, (real)1);
    const realv u = cx / ws, v = cy / ws;
    /* lit without a lookup: N.L <= 0, behind the map's eye, or off the map */
    const intv skip = !(ndotl > (real)0) | !(w > GEOM_EPS)
                    | !(u >= (real)-1 & u <= (real)1 & v >= (real)-1 & v <= (real)1);
    if (!clshade_any(~skip)) return RV(1);
    const real half_size = (real)0.5 * (real)size;
    const realv us = SEL(skip, (real)0, u), vs = SEL(skip, (real)0, v);
    const intv tx = S_IMIN(S_TO_INT((us + (real)1) * half_size), size - 1);
    const intv ty = S_IMIN(S_TO_INT(((real)1 - vs) * half_size), size - 1);

    const realv c = R_MIN(ndotl, (real)1);
    const realv s = R_SQRT((real)1 - c * c);
    const realv tan_theta = s / R_MAX(c, (real)1 / SHADOW_MAX_SLOPE);
    const int r = (int)rec[SHADOW_RADIUS];
    const realv texel = rec[SHADOW_TEXEL] + rec[SHADOW_TEXEL + 1] * depth;
    const realv z = depth - texel * (SHADOW_BIAS_CONST + SHADOW_BIAS_SLOPE * (real)(r + 1) * tan_theta);

    __global const real *map = maps + (size_t)rec[SHADOW_OFFSET] * 256;
    const int bshift = (int)rec[SHADOW_BOUNDS];
    if (bshift > 0) {
        /* the blocks' bounds decide the lanes whose every tap agrees: lit
         * (1, as every tap lit gives) or not (0); the taps are read only
         * when some lane lies between */
        const int n = size >> bshift;
        const intv at = (((ty >> bshift) * n + (tx >> bshift)) << 1);
        __global const real *bounds = map + (size_t)size * (size_t)size;
        const intv lit_all = skip | (z <= clshade_gather(bounds, at));
        const intv dark = z > clshade_gather(bounds + 1, at);
        if (!clshade_any(~(lit_all | dark))) return SEL(lit_all, (real)1, (real)0);
    }
    intv lit = 0;
    for (int j = -r; j <= r; ++j) {
        const intv line = S_ICLAMP(ty + j, size - 1) * size;
        for (int i = -r; i <= r; ++i) {
            const intv idx = line + S_ICLAMP(tx + i, size - 1);
            lit -= z <= clshade_gather(map, idx);          /* a true comparison is -1 */
        }
    }
    return SEL(skip, (real)1, S_TO_REAL(lit) / (real)((2 * r + 1) * (2 * r + 1)));
}
#endif

/* The same for VW points: the lookups are gathers, one lane at a time. */
CLSHADE_INLINE realv clshade_shadow(realv px, realv py, realv pz, realv ndotl,
                                    __global const real *rec, __global const real *maps)
{
#if VW == 1
    return clshade_shadow1(px, py, pz, ndotl, rec, maps);
#else
#ifndef CLSHADE_DOUBLE
    if (!(rec[SHADOW_FACES] > (real)1)) return clshade_shadow_flat(px, py, pz, ndotl, rec, maps);
#endif
    union { realv v; real a[VW]; } X, Y, Z, C, out;
    X.v = px; Y.v = py; Z.v = pz; C.v = ndotl;
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) out.a[j] = clshade_shadow1(X.a[j], Y.a[j], Z.a[j], C.a[j], rec, maps);
    return out.v;
#endif
}

/* Light k of the lights array at VW points, its diffuse and specular scaled
 * by the point's visibility (its ambient kept): clshade_light_term, then the
 * shadow.  kind and with_range are compile-time constants, as there. */
CLSHADE_INLINE void clshade_shadowed_term(const int kind, const int with_range, const int k,
                                          realv px, realv py, realv pz,
                                          realv Nx, realv Ny, realv Nz, realv has_normal,
                                          realv Ex, realv Ey, realv Ez, realv shininess,
                                          __global const real *lights,
                                          const int n_toon_bands, __global const real *toon_bands,
                                          __global const real *shadows, __global const real *shadow_maps,
                                          realv *acc)
{
    __global const real *lt = lights + k * LIGHT_STRIDE;
    __global const real *rec = shadows + k * SHADOW_STRIDE;
    if (rec[SHADOW_SIZE] == (real)0) {          /* casts no shadows (uniform branch) */
        clshade_light_term(kind, with_range, px, py, pz, Nx, Ny, Nz, has_normal, RV(1), Ex, Ey, Ez, shininess,
                           lt, n_toon_bands, toon_bands, acc);
        return;
    }
    realv part[9];
    CLSHADE_UNROLL
    for (int j = 0; j < 9; ++j) part[j] = RV(0);
    clshade_light_term(kind, with_range, px, py, pz, Nx, Ny, Nz, has_normal, RV(1), Ex, Ey, Ez, shininess,
                       lt, n_toon_bands, toon_bands, part);
    /* N.L for the slope-scaled bias (the same L as the light term's) */
    const real w = (kind == KIND_DIRECTIONAL) ? (real)0 : (kind == KIND_ANY ? lt[LIGHT_POSITION + 3] : (real)1);
    realv Lx, Ly, Lz;
    clshade_unit3(lt[LIGHT_POSITION] - px * w, lt[LIGHT_POSITION + 1] - py * w,
                  lt[LIGHT_POSITION + 2] - pz * w, &Lx, &Ly, &Lz);
    const realv vis = clshade_shadow(px, py, pz, has_normal * (Lx * Nx + Ly * Ny + Lz * Nz), rec, shadow_maps);
    CLSHADE_UNROLL
    for (int j = 0; j < 3; ++j) acc[j] += part[j];
    CLSHADE_UNROLL
    for (int j = 3; j < 9; ++j) acc[j] += vis * part[j];
}

/* The main light loops of clshade_light with shadows: the same order and
 * the same specialisation (N_DIR, N_POINT, N_SPOT, NO_RANGE) as there. */
CLSHADE_INLINE void clshade_shadowed_lights(realv px, realv py, realv pz,
                                            realv Nx, realv Ny, realv Nz, realv has_normal,
                                            realv Ex, realv Ey, realv Ez, realv shininess,
                                            const int n_lights, __global const real *lights,
                                            const int n_toon_bands, __global const real *toon_bands,
                                            __global const real *shadows, __global const real *shadow_maps,
                                            realv *acc)
{
#ifdef NO_RANGE
    const int with_range = 0;
#else
    const int with_range = 1;
#endif
#if defined(N_DIR) && defined(N_POINT) && defined(N_SPOT)
#pragma unroll
    for (int k = 0; k < N_DIR; ++k)
        clshade_shadowed_term(KIND_DIRECTIONAL, with_range, k, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez,
                              shininess, lights, n_toon_bands, toon_bands, shadows, shadow_maps, acc);
#pragma unroll
    for (int k = N_DIR; k < N_DIR + N_POINT; ++k)
        clshade_shadowed_term(KIND_POINT, with_range, k, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez,
                              shininess, lights, n_toon_bands, toon_bands, shadows, shadow_maps, acc);
#pragma unroll
    for (int k = N_DIR + N_POINT; k < N_DIR + N_POINT + N_SPOT; ++k)
        clshade_shadowed_term(KIND_SPOT, with_range, k, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez,
                              shininess, lights, n_toon_bands, toon_bands, shadows, shadow_maps, acc);
#else
    for (int k = 0; k < n_lights; ++k)
        clshade_shadowed_term(KIND_ANY, with_range, k, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez,
                              shininess, lights, n_toon_bands, toon_bands, shadows, shadow_maps, acc);
#endif
}

#endif /* CLSHADE_SHADOW_H */
