/* lighting.h: the one lighting model of clshade.
 *
 * Every kernel (per pixel, per vertex, per face, arbitrary points) calls
 * clshade_light() below, so flat, Gouraud, Phong and toon differ only in the
 * point set they light.  The equations are DESIGN.md's (eye space, eye at the
 * origin):
 *
 *   L = normalize(Lpos.xyz - p * Lpos.w)      w = 1 point/spot, w = 0 directional
 *   E = normalize(-p)
 *   H = normalize(L + E)      (Blinn)    R = 2 (L.N) N - L      (Phong)
 *   I = sum_k  ka Ia_k + att_k spot_k (kd Id_k max(L.N, 0) + ks Is_k max(N.H, 0)^beta)
 *   specular = 0 where L.N <= 0;  spot = 0 outside the cone, cos(phi)^alpha inside;
 *   att = 1 / (kc + kl d + kq d^2)   (1 for directional lights)
 * A light with a range r > 0 is multiplied as a whole (ambient included) by
 * the window  win = clamp(1 - (d/r)^4, 0, 1)^2, which is 0 from d = r on, so
 * such a light can be culled exactly.  Lights without a range contribute
 * their ambient through the material's precomputed sum of ka Ia_k.
 *
 * Build options (set by clshade.programs / clshade.plan):
 *   CLSHADE_DOUBLE     real = double (needs cl_khr_fp64)
 *   CLSHADE_FAST       built with -cl-fast-relaxed-math
 *   SPECULAR_PHONG     reflect-vector specular instead of Blinn's half vector
 *   TOON               quantise L.N to the lower edge of its band
 * Specialisation (absent = the uber kernel: every feature behind run-time tests):
 *   N_DIR, N_POINT, N_SPOT   compile-time counts of the lights array, which the
 *                            host orders directional, point, spot
 *   NO_ATTENUATION     every positional light has kl = kq = 0 (1/kc is folded
 *                      into its products on the host)
 *   NO_SPECULAR        every ks * Is is zero
 *   NO_RANGE           no light in the lights array has a range (the tiled
 *                      extra lights always have one)
 *   NO_AMBIENT         every material's ambient sum is zero
 *   TILED              (shade_pixels) range-limited lights come per screen tile
 *
 * Numerical contract (the same constants are in clshade/reference.py):
 *   - a vector whose largest component is <= GEOM_EPS has no direction:
 *     zero normal -> ambient only; light at the point -> L = N;
 *     point at the eye -> E = N
 *   - |L + E| too small (L = -E) -> no specular
 *   - powers: x^0 = 1 for every x >= 0, 0^y = 0 for y > 0 (no pow(0,0) NaN)
 *   - a point within SPOT_EDGE_EPS (in cosine) of the cone's edge is inside
 *   - the attenuation denominator is floored at ATT_MIN_DENOM (finite at d = 0)
 * No sanitising relies on isnan(): -cl-fast-relaxed-math assumes finite values,
 * and the host rejects non-finite input before any kernel runs.
 */
#ifndef CLSHADE_LIGHTING_H
#define CLSHADE_LIGHTING_H

#ifdef CLSHADE_DOUBLE
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
typedef double real;
#else
typedef float real;
#endif

/* Everything is forced inline: PoCL vectorises the loop over work-items only
 * when it contains no call and no inner loop (light loops have compile-time
 * counts in specialised builds and are unrolled). */
#define CLSHADE_INLINE inline __attribute__((always_inline))

/* Maths on clang's builtins where there is clang (PoCL, most GPU drivers):
 * they become LLVM intrinsics, which vectorise, whereas PoCL 3.0's library
 * fabs/fmax/sqrt are opaque calls that stop its vectoriser.  Same IEEE results. */
#if defined(__clang__) && !defined(CLSHADE_NO_BUILTINS)
#ifdef CLSHADE_DOUBLE
#define R_SQRT(x) __builtin_sqrt(x)
#define R_FABS(x) __builtin_fabs(x)
#define R_FMAX(a, b) __builtin_fmax(a, b)
#define R_FMIN(a, b) __builtin_fmin(a, b)
#else
#define R_SQRT(x) __builtin_sqrtf(x)
#define R_FABS(x) __builtin_fabsf(x)
#define R_FMAX(a, b) __builtin_fmaxf(a, b)
#define R_FMIN(a, b) __builtin_fminf(a, b)
#endif
#else
#define R_SQRT(x) sqrt(x)
#define R_FABS(x) fabs(x)
#define R_FMAX(a, b) fmax(a, b)
#define R_FMIN(a, b) fmin(a, b)
#endif

#define GEOM_EPS ((real)1e-30)
#define HALF_EPS ((real)1e-6)
#define SPOT_EDGE_EPS ((real)1e-6)
#define ATT_MIN_DENOM ((real)1e-6)

/* Record layouts, mirrored by clshade/packing.py. */
#define LIGHT_STRIDE 16   /* x y z w | dx dy dz cos_cutoff | exponent kc kl kq | is_spot range 0 0 */
#define PRODUCT_STRIDE 9  /* per (material, light): ka*Ia rgb (ranged lights only) | kd*Id rgb | ks*Is rgb */
#define MATERIAL_STRIDE 8 /* shininess alpha | ambient sum rgb (lights without range) | 0 0 0 */

#define KIND_DIRECTIONAL 0
#define KIND_POINT 1
#define KIND_SPOT 2
#define KIND_ANY 3        /* decided per light at run time (uber kernel, tile lists) */

/* The arguments every lighting kernel takes, in this order.  The "extra"
 * lights are the range-limited ones of tiled shading; kernels that do not
 * tile pass n_extra = 0. */
#define LIGHTING_PARAMS                                                        \
    const int n_lights,                  /* lights in `lights` */              \
    __global const real *lights,         /* n_lights * LIGHT_STRIDE, eye space */ \
    __global const real *products,       /* n_materials * n_lights * PRODUCT_STRIDE */ \
    __global const real *materials,      /* n_materials * MATERIAL_STRIDE */   \
    const int n_toon_bands,              /* entries in toon_bands */           \
    __global const real *toon_bands,     /* band lower edges, ascending */     \
    const int n_extra,                   /* range-limited lights for tiles */  \
    __global const real *extra_lights,   /* n_extra * LIGHT_STRIDE */          \
    __global const real *extra_products  /* n_materials * n_extra * PRODUCT_STRIDE */

#define LIGHTING_ARGS n_lights, lights, products, materials, n_toon_bands, toon_bands, \
                      n_extra, extra_lights, extra_products

/* Unit vector of (x, y, z) that neither overflows nor underflows: divide by
 * the largest component first (a hand-written v * rsqrt(dot(v, v)) overflows
 * at 1e19 and loses denormals).  Returns the length, or 0 (and a zero vector)
 * when the vector is too short to have a direction. */
CLSHADE_INLINE real clshade_unit3(real x, real y, real z, real *ux, real *uy, real *uz)
{
    const real m = R_FMAX(R_FABS(x), R_FMAX(R_FABS(y), R_FABS(z)));
    const int ok = m > GEOM_EPS;
    const real inv_m = ok ? (real)1 / m : (real)0;
    x *= inv_m; y *= inv_m; z *= inv_m;          /* components in [-1, 1] */
    const real l = R_SQRT(x * x + y * y + z * z);
    const real inv_l = ok ? (real)1 / l : (real)0;
    *ux = x * inv_l; *uy = y * inv_l; *uz = z * inv_l;
    return ok ? m * l : (real)0;
}

#ifndef CLSHADE_DOUBLE
/* log2(x) for x > 0 (float): exponent from the bits, and for the mantissa m
 * in [R_SQRT(1/2), R_SQRT(2)) the series log(m) = 2 atanh(s), s = (m-1)/(m+1),
 * |s| <= 0.172, to s^11 (relative error below 1e-8).  PoCL's pow() is a
 * scalar library call that costs ~40x this and blocks vectorisation. */
CLSHADE_INLINE float clshade_log2f(float x)
{
    int bits = as_int(x);
    int e = ((bits >> 23) & 0xff) - 127;
    float m = as_float((bits & 0x007fffff) | 0x3f800000);      /* [1, 2) */
    const int big = m > 1.41421356f;
    m = big ? m * 0.5f : m;
    e = big ? e + 1 : e;
    const float s = (m - 1.0f) / (m + 1.0f);
    const float s2 = s * s;
    const float series = s * (2.0f + s2 * (0.666666667f + s2 * (0.4f + s2 * (0.285714286f
                         + s2 * (0.222222222f + s2 * 0.181818182f)))));
    return (float)e + series * 1.44269504f;
}

/* 2^y for y <= 0 (float): 2^n from the bits, 2^f for f in [-1/2, 1/2] by its
 * Taylor series to degree 7 (relative error below 1e-8); results below the
 * normal range (y < -126) are 0, which is what the contract asks of huge
 * exponents. */
CLSHADE_INLINE float clshade_exp2f(float y)
{
    const float n = (float)(int)(y - 0.5f);     /* y <= 0: an integer within 1/2 (rint() is a call) */
    const float f = (y - n) * 0.693147181f;                     /* e^f, |f| <= 0.347 */
    const float p = 1.0f + f * (1.0f + f * (0.5f + f * (0.166666667f + f * (0.0416666667f
                    + f * (0.00833333333f + f * (0.00138888889f + f * 0.000198412698f))))));
    const int ni = (int)(n > -127.0f ? n : -127.0f);
    const float scale = as_float((ni + 127) << 23);
    return (n < -126.0f) ? 0.0f : p * scale;
}
#endif

/* x^y for x in [0, 1], y >= 0, with x^0 = 1 and 0^y = 0 for y > 0. */
CLSHADE_INLINE real clshade_pow01(real x, real y)
{
#ifdef CLSHADE_DOUBLE
    const real p = pow(x, y);
#else
#ifdef CLSHADE_FAST
    /* the fast build's reciprocals are approximate (about 1e-7 relative), so
     * a dot product of two unit vectors that should be 1 can come out just
     * below it; snap those to 1, or 1^1e4 would lose 0.1% */
    x = (x >= 1.0f - 2e-7f) ? 1.0f : x;
#endif
    const real p = clshade_exp2f(y * clshade_log2f(R_FMAX(x, 1e-30f)));
#endif
    return (y == (real)0) ? (real)1 : ((x > (real)0) ? p : (real)0);
}

CLSHADE_INLINE real clshade_clamp01(real x) { return R_FMIN(R_FMAX(x, (real)0), (real)1); }

/* One light's contribution at a point.  kind and with_range are
 * compile-time constants at every call site, so each specialised loop keeps
 * only its own code. */
CLSHADE_INLINE void clshade_light_term(const int kind, const int with_range,
                               real px, real py, real pz,
                               real Nx, real Ny, real Nz, int has_normal,
                               real Ex, real Ey, real Ez, real shininess,
                               __global const real *lt, __global const real *pr,
                               const int n_toon_bands, __global const real *toon_bands,
                               real *r, real *g, real *b)
{
    const real w = (kind == KIND_DIRECTIONAL) ? (real)0 : (kind == KIND_ANY ? lt[3] : (real)1);
    real Lx, Ly, Lz;
    const real d = clshade_unit3(lt[0] - px * w, lt[1] - py * w, lt[2] - pz * w, &Lx, &Ly, &Lz);
    if (kind != KIND_DIRECTIONAL && !(d > (real)0)) {
        Lx = Nx; Ly = Ny; Lz = Nz;       /* light at the point: L = N */
    }

    real att = (real)1;
#ifndef NO_ATTENUATION
    if (kind != KIND_DIRECTIONAL) {
        const real a = (real)1 / R_FMAX(lt[9] + d * lt[10] + d * d * lt[11], ATT_MIN_DENOM);
        att = (w != (real)0) ? a : (real)1;
    }
#endif

    real spot = (real)1;
    if (kind == KIND_SPOT || kind == KIND_ANY) {
        const real cos_phi = -(Lx * lt[4] + Ly * lt[5] + Lz * lt[6]);
        const real s = (cos_phi >= lt[7] - SPOT_EDGE_EPS)
                     ? clshade_pow01(clshade_clamp01(cos_phi), lt[8]) : (real)0;
        spot = (kind == KIND_SPOT || lt[12] != (real)0) ? s : (real)1;
    }

    real win = (real)1;
    if (with_range && kind != KIND_DIRECTIONAL) {
        const real range = lt[13];
        const real q = d / R_FMAX(range, GEOM_EPS);
        const real q2 = q * q;
        const real t = clshade_clamp01((real)1 - q2 * q2);
        win = (range > (real)0) ? t * t : (real)1;
    }

    const real LdotN = Lx * Nx + Ly * Ny + Lz * Nz;
#ifdef TOON
    real kd_term = (real)0;       /* below every band (L.N < lowest edge): 0 */
    for (int i = 0; i < n_toon_bands; ++i)
        kd_term = (LdotN >= toon_bands[i]) ? toon_bands[i] : kd_term;
#else
    real kd_term = clshade_clamp01(LdotN);
#endif

    real ks_term = (real)0;
#ifndef NO_SPECULAR
#ifdef SPECULAR_PHONG
    {
        const real Rx = (real)2 * LdotN * Nx - Lx;
        const real Ry = (real)2 * LdotN * Ny - Ly;
        const real Rz = (real)2 * LdotN * Nz - Lz;
        ks_term = clshade_pow01(clshade_clamp01(Rx * Ex + Ry * Ey + Rz * Ez), shininess);
    }
#else
    {
        const real hx = Lx + Ex, hy = Ly + Ey, hz = Lz + Ez;
        const real hm = R_FMAX(R_FABS(hx), R_FMAX(R_FABS(hy), R_FABS(hz)));
        real Hx, Hy, Hz;
        clshade_unit3(hx, hy, hz, &Hx, &Hy, &Hz);
        const real k = clshade_pow01(clshade_clamp01(Nx * Hx + Ny * Hy + Nz * Hz), shininess);
        ks_term = (hm > HALF_EPS) ? k : (real)0;   /* L = -E: half vector undefined, no specular */
    }
#endif
    ks_term = (LdotN > (real)0) ? ks_term : (real)0;
#endif

    const real s = has_normal ? att * spot * win : (real)0;
    if (with_range) {          /* ambient of a range-limited light, windowed too */
        *r += win * pr[0]; *g += win * pr[1]; *b += win * pr[2];
    }
    *r += s * (pr[3] * kd_term + pr[6] * ks_term);
    *g += s * (pr[4] * kd_term + pr[7] * ks_term);
    *b += s * (pr[5] * kd_term + pr[8] * ks_term);
}

/* The lighting of one eye-space point (px, py, pz) with normal (nx, ny, nz)
 * (any length) and material index mat, by every light of `lights` and by the
 * extra lights extra_ids[extra_begin .. extra_end).  Writes RGBA to out[0..3]. */
CLSHADE_INLINE void clshade_light(real px, real py, real pz,
                          real nx, real ny, real nz,
                          int mat, LIGHTING_PARAMS,
                          __global const int *extra_ids, int extra_begin, int extra_end,
                          real *out)
{
    real Nx, Ny, Nz;
    const int has_normal = clshade_unit3(nx, ny, nz, &Nx, &Ny, &Nz) > (real)0;

    real Ex, Ey, Ez;
    if (!(clshade_unit3(-px, -py, -pz, &Ex, &Ey, &Ez) > (real)0)) {
        Ex = Nx; Ey = Ny; Ez = Nz;       /* point at the eye: look along N */
    }

    __global const real *mrec = materials + mat * MATERIAL_STRIDE;
    const real shininess = mrec[0];
#ifdef NO_AMBIENT
    real r = (real)0, g = (real)0, b = (real)0;
#else
    real r = mrec[2], g = mrec[3], b = mrec[4];   /* ambient of the lights without range */
#endif
    __global const real *pr = products + mat * n_lights * PRODUCT_STRIDE;

#ifdef NO_RANGE
#define MAIN_RANGE 0
#else
#define MAIN_RANGE 1
#endif
#if defined(N_DIR) && defined(N_POINT) && defined(N_SPOT)
#pragma unroll
    for (int k = 0; k < N_DIR; ++k)
        clshade_light_term(KIND_DIRECTIONAL, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, pr + k * PRODUCT_STRIDE,
                           n_toon_bands, toon_bands, &r, &g, &b);
#pragma unroll
    for (int k = N_DIR; k < N_DIR + N_POINT; ++k)
        clshade_light_term(KIND_POINT, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, pr + k * PRODUCT_STRIDE,
                           n_toon_bands, toon_bands, &r, &g, &b);
#pragma unroll
    for (int k = N_DIR + N_POINT; k < N_DIR + N_POINT + N_SPOT; ++k)
        clshade_light_term(KIND_SPOT, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, pr + k * PRODUCT_STRIDE,
                           n_toon_bands, toon_bands, &r, &g, &b);
#else
    for (int k = 0; k < n_lights; ++k)
        clshade_light_term(KIND_ANY, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, pr + k * PRODUCT_STRIDE,
                           n_toon_bands, toon_bands, &r, &g, &b);
#endif

    __global const real *xpr = extra_products + mat * n_extra * PRODUCT_STRIDE;
    for (int j = extra_begin; j < extra_end; ++j) {
        const int k = extra_ids[j];
        clshade_light_term(KIND_ANY, 1, px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess,
                           extra_lights + k * LIGHT_STRIDE, xpr + k * PRODUCT_STRIDE,
                           n_toon_bands, toon_bands, &r, &g, &b);
    }
    out[0] = r; out[1] = g; out[2] = b; out[3] = mrec[1];
}

#endif /* CLSHADE_LIGHTING_H */
