/* lighting.h: the one lighting model of clshade.
 *
 * Every kernel (per pixel, per vertex, per face, arbitrary points) calls
 * clshade_light() below, so flat, Gouraud, Phong and toon differ only in the
 * point set they light.  The equations are docs/design.md's (section 2; eye
 * space, eye at the origin):
 *
 *   L = normalize(Lpos.xyz - p * Lpos.w)      w = 1 point/spot, w = 0 directional
 *   E = normalize(-p)    (local viewer: perspective cameras, the eye at the origin)
 *   E = (0, 0, 1)        (VIEWER_AT_INFINITY: orthographic cameras, whose view
 *                         rays are all parallel to -z; GL's non-local viewer)
 *   H = normalize(L + E)      (Blinn)    R = 2 (L.N) N - L      (Phong)
 *   I = sum_k  ka Ia_k + att_k spot_k (kd Id_k max(L.N, 0) + ks Is_k max(N.H, 0)^beta)
 *   specular = 0 where L.N <= 0;  spot = 0 outside the cone, cos(phi)^alpha inside;
 *   att = 1 / (kc + kl d + kq d^2)   (1 for directional lights)
 * A light with a range r > 0 is multiplied as a whole (ambient included) by
 * the window  win = clamp(1 - (d/r)^4, 0, 1)^2, which is 0 from d = r on, so
 * such a light can be culled exactly.  Lights without a range contribute
 * their ambient through one precomputed sum of Ia_k (times the material's ka).
 *
 * Build options (set by clshade.programs / clshade.plan):
 *   CLSHADE_DOUBLE     real = double (needs cl_khr_fp64)
 *   CLSHADE_FAST       built with -cl-fast-relaxed-math
 *   SPECULAR_PHONG     reflect-vector specular instead of Blinn's half vector
 *   TOON               quantise L.N to the lower edge of its band
 *   VIEWER_AT_INFINITY E = (0, 0, 1) at every point (orthographic cameras)
 * Specialisation (absent = the uber kernel: every feature behind run-time tests):
 *   N_DIR, N_POINT, N_SPOT   compile-time counts of the lights array, which the
 *                            host orders directional, point, spot
 *   NO_ATTENUATION     every positional light has kl = kq = 0 (1/kc is folded
 *                      into its colours on the host)
 *   NO_SPECULAR        every ks * Is is zero
 *   NO_RANGE           no light in the lights array has a range (the tiled
 *                      extra lights always have one)
 *   NO_AMBIENT         every ka * Ia is zero
 *   TILED              (shade_pixels) range-limited lights come per screen tile
 *   SHADOWS            some light of the lights array casts shadows: its
 *                      diffuse and specular are scaled by a shadow-map lookup
 *                      (kernels/shadow.h; absent: not compiled at all)
 *   VW                 points per work-item: 1, or 4, 8 or 16 for explicit
 *                      SIMD (CPU devices: PoCL's own vectoriser gives up on
 *                      this kernel; Intel's does better with float16)
 * Device paths (clshade/target.py chooses them per device):
 *   CLSHADE_PORTABLE   OpenCL's own sqrt, fabs, vload/vstore; without it, the
 *                      PoCL 3.0 path: clang builtins and element loads, since
 *                      PoCL 3.0's library versions are out-of-line calls
 *   CLSHADE_POWR       float powers with OpenCL's powr() instead of clshade's
 *                      own log2/exp2 polynomials
 *   CLSHADE_NO_BUILTINS  no clang builtins (implied by CLSHADE_PORTABLE)
 *   CLSHADE_LANEWISE_STORES  the colour image stored lane by lane (Oclgrind's
 *                      target; see clshade_store_rgba)
 *
 * Numerical contract (docs/design.md, section 3; the constants come from
 * clshade/abi.py, which clshade/reference.py shares):
 *   - a vector whose largest component is <= GEOM_EPS has no direction:
 *     zero normal -> ambient only; light at the point -> L = N;
 *     point at the eye -> E = N (local viewer only)
 *   - |L + E| too small (L = -E) -> no specular
 *   - powers: x^0 = 1 for every x >= 0, 0^y = 0 for y > 0 (no pow(0,0) NaN)
 *   - a point within SPOT_EDGE_EPS (in cosine) of the cone's edge is inside
 *   - the attenuation denominator is floored at ATT_MIN_DENOM (finite at d = 0)
 * No sanitising relies on isnan(): -cl-fast-relaxed-math assumes finite values,
 * and the host rejects non-finite input before any kernel runs.
 */
#ifndef CLSHADE_LIGHTING_H
#define CLSHADE_LIGHTING_H

#include "real.h"          /* real, real4 */

#ifndef VW
#define VW 1
#endif

/* realv: VW points at once.  The model below is written once, in terms of
 * realv; with VW = 1 it is plain scalar code, with VW = 4, 8 or 16 every
 * operation is a VW-wide SIMD operation (conditionals are selects, never
 * branches).  Lights are uniform: their parameters are scalars, broadcast. */
#define CLSHADE_CAT_(a, b) a##b
#define CLSHADE_CAT(a, b) CLSHADE_CAT_(a, b)
#if VW == 1
typedef real realv;
#define RV(x) ((real)(x))
#elif VW == 4 || VW == 8 || VW == 16
#ifdef CLSHADE_DOUBLE
typedef CLSHADE_CAT(double, VW) realv;
#else
typedef CLSHADE_CAT(float, VW) realv;
typedef CLSHADE_CAT(int, VW) intv;
#endif
#define RV(x) ((realv)(x))
#else
#error "VW must be 1, 4, 8 or 16"
#endif

/* The VW lanes of a vector literal from a per-lane expression L(j, a)
 * (j = 0 .. VW-1, a literal; a passed through): the element lists of the
 * loads, gathers, per-lane builtins and masks, written once for every VW. */
#define CLSHADE_LANES4(L, a) L(0, a), L(1, a), L(2, a), L(3, a)
#define CLSHADE_LANES8(L, a) CLSHADE_LANES4(L, a), L(4, a), L(5, a), L(6, a), L(7, a)
#define CLSHADE_LANES16(L, a) CLSHADE_LANES8(L, a), L(8, a), L(9, a), L(10, a), L(11, a), \
                              L(12, a), L(13, a), L(14, a), L(15, a)
#define CLSHADE_LANES(L, a) CLSHADE_CAT(CLSHADE_LANES, VW)(L, a)

/* Everything is forced inline: no call may stay in the loop PoCL builds
 * around the work-items. */
#define CLSHADE_INLINE inline __attribute__((always_inline))

/* Loops with a small fixed trip count are unrolled on request: PoCL 3.0
 * leaves them as loops, and a private array indexed in a loop stays in
 * memory, which PoCL then keeps once per work-item (a stack array as long
 * as the work-group); unrolled, the arrays become registers. */
#define CLSHADE_UNROLL _Pragma("unroll")

/* VW consecutive reals from p + off (a realv), as VW element loads, which
 * LLVM merges into one unaligned vector load: PoCL 3.0's vload8 is an
 * out-of-line call, and every call in the work-item loop spills all vector
 * registers around it. */
#if VW == 1
#define LOADV(p, off) ((p)[off])
#elif defined(CLSHADE_PORTABLE)
#define LOADV(p, off) CLSHADE_CAT(vload, VW)(0, (p) + (off))
#else
#define LOADV(p, off) clshade_loadv((p) + (off))
CLSHADE_INLINE realv clshade_loadv(__global const real *p)
{
#define CLSHADE_ELEMENT(j, q) q[j]
    return (realv)(CLSHADE_LANES(CLSHADE_ELEMENT, p));
#undef CLSHADE_ELEMENT
}
#endif

#if VW > 1
/* lane j of a vector x, for literal j: x.s0 .. x.sf */
#define CLSHADE_S0(x) (x).s0
#define CLSHADE_S1(x) (x).s1
#define CLSHADE_S2(x) (x).s2
#define CLSHADE_S3(x) (x).s3
#define CLSHADE_S4(x) (x).s4
#define CLSHADE_S5(x) (x).s5
#define CLSHADE_S6(x) (x).s6
#define CLSHADE_S7(x) (x).s7
#define CLSHADE_S8(x) (x).s8
#define CLSHADE_S9(x) (x).s9
#define CLSHADE_S10(x) (x).sa
#define CLSHADE_S11(x) (x).sb
#define CLSHADE_S12(x) (x).sc
#define CLSHADE_S13(x) (x).sd
#define CLSHADE_S14(x) (x).se
#define CLSHADE_S15(x) (x).sf
#endif

/* sqrt and fabs on clang's builtins where there is clang (PoCL, most GPU
 * drivers): they become LLVM intrinsics (one vsqrtps, one vandps), whereas
 * PoCL 3.0's library fabs/sqrt are out-of-line calls, for vectors too, and
 * each call spills every live vector register.  Vector code applies the
 * builtin per lane, which LLVM turns back into one vector instruction.
 * Same IEEE results either way. */
#if defined(__clang__) && !defined(CLSHADE_NO_BUILTINS) && !defined(CLSHADE_PORTABLE)
#ifdef CLSHADE_DOUBLE
#define R_SQRT1(x) __builtin_sqrt(x)
#define R_FABS1(x) __builtin_fabs(x)
#else
#define R_SQRT1(x) __builtin_sqrtf(x)
#define R_FABS1(x) __builtin_fabsf(x)
#endif
#if VW == 1
#define R_SQRT(x) R_SQRT1(x)
#define R_FABS(x) R_FABS1(x)
#else
#define CLSHADE_SQRT_LANE(j, v) R_SQRT1(CLSHADE_S##j(v))
#define CLSHADE_FABS_LANE(j, v) R_FABS1(CLSHADE_S##j(v))
CLSHADE_INLINE realv clshade_sqrtv(realv x) { return (realv)(CLSHADE_LANES(CLSHADE_SQRT_LANE, x)); }
CLSHADE_INLINE realv clshade_fabsv(realv x) { return (realv)(CLSHADE_LANES(CLSHADE_FABS_LANE, x)); }
#define R_SQRT(x) clshade_sqrtv(x)
#define R_FABS(x) clshade_fabsv(x)
#endif
#else
#define R_SQRT(x) sqrt(x)
#define R_FABS(x) fabs(x)
#endif
/* max/min as selects (valid for the finite values the contract guarantees) */
#define R_MAX(a, b) ((a) > (b) ? RV(a) : RV(b))
#define R_MIN(a, b) ((a) < (b) ? RV(a) : RV(b))
/* c ? a : b for a realv condition; the scalar operands are broadcast first */
#define SEL(c, a, b) ((c) ? RV(a) : RV(b))

/* The numerical contract's constants, the record offsets (LIGHT_*, MATERIAL_*),
 * the light kinds (KIND_*) and the parameter lists (LIGHTING_PARAMS, ...) come
 * from the prelude that clshade/abi.py generates and clshade/programs.py puts
 * in front of every kernel source; see docs/design.md, "The kernel interface".
 * The material factors out of the sum over lights (sum_k kd Id_k t_k =
 * kd sum_k Id_k t_k), so a light carries its own colours and a point reads
 * its material once. */
#define GEOM_EPS ((real)CLSHADE_GEOM_EPS)
#define HALF_EPS ((real)CLSHADE_HALF_EPS)
#define SPOT_EDGE_EPS ((real)CLSHADE_SPOT_EDGE_EPS)
#define ATT_MIN_DENOM ((real)CLSHADE_ATT_MIN_DENOM)

/* A material for VW points (gathered per point when they differ). */
typedef struct {
    realv shininess, alpha, ka[3], kd[3], ks[3];
} clshade_material;

/* Unit vector of (x, y, z) that neither overflows nor underflows: scale by
 * the largest component first (a hand-written v * rsqrt(dot(v, v)) overflows
 * at 1e19 and loses denormals).  Returns the length, or 0 (and a zero vector)
 * when the vector is too short to have a direction. */
CLSHADE_INLINE realv clshade_unit3(realv x, realv y, realv z, realv *ux, realv *uy, realv *uz)
{
    const realv m = R_MAX(R_FABS(x), R_MAX(R_FABS(y), R_FABS(z)));
    const realv ok = SEL(m > GEOM_EPS, 1, 0);
    const realv inv_m = SEL(ok > 0, RV(1) / R_MAX(m, GEOM_EPS), 0);
    x *= inv_m; y *= inv_m; z *= inv_m;          /* components in [-1, 1] */
    const realv l = R_SQRT(x * x + y * y + z * z);
    const realv inv_l = SEL(ok > 0, RV(1) / R_MAX(l, RV(1)), 0);   /* l >= 1 when ok */
    *ux = x * inv_l; *uy = y * inv_l; *uz = z * inv_l;
    return ok * m * l;
}

#ifndef CLSHADE_DOUBLE
#if VW == 1
#define AS_INTV as_int
#define AS_REALV as_float
/* casts, not convert_float/convert_int (the same conversions: to nearest
 * and toward zero): Intel's CPU compiler, vectorising scalar work-items,
 * has no vector form of those builtins and runs them lane by lane */
#define TO_REALV(x) ((float)(x))
#define TO_INTV(x) ((int)(x))
typedef int intv;
#else
#define AS_INTV CLSHADE_CAT(as_int, VW)
#define AS_REALV CLSHADE_CAT(as_float, VW)
/* clang's vector conversions where the compiler is clang (every runtime
 * clshade has met), on both kernel paths: PoCL 3.0 links convert_floatN and
 * convert_intN from a kernel library built for the host's vector extensions,
 * and on AVX-512 CPUs its LLVM 14 does not know (an AMD Zen 4) it then
 * aborts the process compiling the 16-point float kernels ("LLVM ERROR:
 * Cannot select: ... X86ISD::FILD"; docs/devices.md); the builtin is the same
 * conversion (to nearest, toward zero), compiled for the kernel's target */
#if defined(__clang__)
#define TO_REALV(x) __builtin_convertvector((x), realv)
#define TO_INTV(x) __builtin_convertvector((x), intv)
#else
#define TO_REALV CLSHADE_CAT(convert_float, VW)
#define TO_INTV CLSHADE_CAT(convert_int, VW)
#endif
#endif
/* log2(x) - shift for a normal float x > 0 (float): exponent from the bits,
 * less the whole number shift (exactly, in integers), and for the mantissa m
 * in [sqrt(1/2), sqrt(2)) the series log(m) = 2 atanh(s), s = (m-1)/(m+1),
 * |s| <= 0.172, to s^11 (relative error below 1e-8).  PoCL's pow() is a
 * scalar library call that costs ~40x this.  x = 0 gives a finite number. */
CLSHADE_INLINE realv clshade_log2f(realv x, const int shift)
{
    /* x = 2^e m with m in [sqrt(1/2), sqrt(2)), in integer arithmetic only:
     * adding 0x3f800000 - 0x3f3504f4 carries into the exponent exactly when
     * the mantissa of x is above sqrt(2) (as a float, 0x3fb504f3), and the
     * low 23 bits plus 0x3f3504f4 are then m / 2.  No comparison is turned
     * into an integer: Oclgrind 21.10 evaluates -(int8)(a > b), and the
     * zero-extension clang makes of it, as 255 instead of 1 (docs/devices.md). */
    const intv bits = AS_INTV(x) + (0x3f800000 - 0x3f3504f4);
    const intv e = (bits >> 23) - (127 + shift);
    const realv m = AS_REALV((bits & 0x007fffff) + 0x3f3504f4);
    const realv s = (m - 1.0f) / (m + 1.0f);
    const realv s2 = s * s;
    const realv series = s * (2.0f + s2 * (0.666666667f + s2 * (0.4f + s2 * (0.285714286f
                         + s2 * (0.222222222f + s2 * 0.181818182f)))));
    return TO_REALV(e) + series * 1.44269504f;
}

/* 2^y for y <= 0 (float): 2^n from the bits, 2^f for f in [-1/2, 1/2] by its
 * Taylor series to degree 7 (relative error below 1e-8); results below the
 * normal range (y < -126) are 0, which is what the contract asks of huge
 * exponents. */
CLSHADE_INLINE realv clshade_exp2f(realv y)
{
    const realv yc = R_MAX(y, RV(-127.0f));
    const intv ni = TO_INTV(yc - 0.5f);            /* truncation: an integer within 1/2 of yc */
    const realv n = TO_REALV(ni);
    const realv f = (yc - n) * 0.693147181f;       /* e^f, |f| <= 0.347 */
    const realv p = 1.0f + f * (1.0f + f * (0.5f + f * (0.166666667f + f * (0.0416666667f
                    + f * (0.00833333333f + f * (0.00138888889f + f * 0.000198412698f))))));
    const realv scale = AS_REALV((ni + 127) << 23);
    return SEL(y < -126.0f, 0, p * scale);
}
#endif

/* Diffuse-only lighting (NO_SPECULAR, float, no shadow maps) needs no unit
 * vectors: only cos(N, L), which is (N . L) / sqrt((N . N)(L . L)).  With N
 * and L each scaled first by a power of two (exact) that brings its largest
 * component's magnitude into [1, 2), both squared lengths lie in [1, 12],
 * so that quotient neither overflows nor underflows for any finite vectors
 * (what clshade_unit3's scaling by the largest component is for), and it
 * takes one square root and one division per point and light, where the
 * unit vectors N and L take a square root and two divisions each (the
 * light math of a one-light diffuse frame: 1.15 ms of its 3.4 ms kernel at
 * 1920x1080 on PoCL, an AMD Zen 4, against 0.67 ms this way).  The specular
 * terms need the unit vectors (the half vector, the reflection), and so do
 * the shadow maps' slope-scaled bias: they keep clshade_unit3. */
#if defined(NO_SPECULAR) && !defined(SHADOWS) && !defined(CLSHADE_DOUBLE)
#define CLSHADE_COSINE_ONLY 1
#elif defined(CLSHADE_EXPECT_COSINE_ONLY)
/* tests/test_diffuse_only.py builds with this to show which builds take the path below */
#error "CLSHADE_EXPECT_COSINE_ONLY: this build lights with unit vectors, not cos(N, L) alone"
#endif
#ifdef CLSHADE_COSINE_ONLY
/* (x, y, z) times 2^(127 - e), exactly, e the biased exponent of its
 * largest magnitude m: the scaled largest magnitude is in [1, 2).  m is
 * below 2^127 (e <= 253, so the factor is a normal float): every position
 * and light lies within +-1e18 (validate.MAX_COORDINATE), and a difference
 * of two within 2e18.  Below the normal range (e = 0) the factor is 2^127
 * and the result short: the caller substitutes for vectors not above
 * GEOM_EPS.  Returns m; *unscale = 2^(e - 127) (0 for e = 0), by which a
 * length of the scaled vector becomes one of (x, y, z).  The factors are
 * made from m's exponent bits alone, with no comparison turned into a
 * number (Oclgrind 21.10 gets those wrong, see clshade_log2f). */
CLSHADE_INLINE realv clshade_pow2_scaled3(realv x, realv y, realv z, realv *sx, realv *sy, realv *sz,
                                          realv *unscale)
{
    const realv m = R_MAX(R_FABS(x), R_MAX(R_FABS(y), R_FABS(z)));
    const intv exponent = AS_INTV(m) & 0x7f800000;                         /* e << 23 */
    const realv scale = AS_REALV(0x7f000000 - exponent);                    /* (254 - e) << 23 */
    *unscale = AS_REALV(exponent);
    *sx = x * scale; *sy = y * scale; *sz = z * scale;
    return m;
}
#endif

/* x^y for x in [0, 1], y >= 0, with x^0 = 1 and 0^y = 0 for y > 0. */
CLSHADE_INLINE realv clshade_pow01(realv x, realv y)
{
#ifdef CLSHADE_DOUBLE
    const realv p = pow(x, y);
#else
#ifdef CLSHADE_FAST
    /* the fast build's reciprocals are approximate (about 1e-7 relative), so
     * a dot product of two unit vectors that should be 1 can come out just
     * below it; snap those to 1, or 1^1e4 would lose 0.1% */
    x = SEL(x >= 1.0f - 2e-7f, 1, x);
#endif
#ifdef CLSHADE_POWR
    const realv p = powr(SEL(x > 0, x, 1), y);     /* powr(0, 0) is NaN; 0 is answered below */
#else
    /* clshade_log2f reads a normal float's exponent: every base x in [0, 1] is
     * scaled by 2^64 (exact; denormals, down to 1.4e-45, become normal) and
     * 64 comes off its exponent in integers, so a normal base gets the same
     * bits as unscaled.  (A floor at 1e-30, as before, gave (1e-30)^y for
     * every smaller base: 0.50 for (1e-35)^0.01 = 0.45.)  x = 0 is answered
     * below. */
    const realv p = clshade_exp2f(y * clshade_log2f(x * 0x1.0p64f, 64));
#endif
#endif
    return SEL(y == 0, 1, SEL(x > 0, p, 0));
}

CLSHADE_INLINE realv clshade_clamp01(realv x) { return R_MIN(R_MAX(x, RV(0)), RV(1)); }

/* One light's contribution at VW points.  kind and with_range are
 * compile-time constants at every call site, so each specialised loop keeps
 * only its own code. */
CLSHADE_INLINE void clshade_light_term(const int kind, const int with_range,
                               realv px, realv py, realv pz,
                               realv Nx, realv Ny, realv Nz, realv has_normal, realv n2,
                               realv Ex, realv Ey, realv Ez, realv shininess,
                               __global const real *lt,
                               const int n_toon_bands, __global const real *toon_bands,
                               realv *acc)     /* ambient rgb | diffuse rgb | specular rgb */
{
    const real w = (kind == KIND_DIRECTIONAL) ? (real)0 : (kind == KIND_ANY ? lt[LIGHT_POSITION + 3] : (real)1);
    realv Lx, Ly, Lz;
#ifdef CLSHADE_COSINE_ONLY
    /* N: the normal scaled by a power of two, n2 its squared length (clshade_light); L the
     * same way.  d, |L|, only where attenuation, a range or a spot cone reads it. */
    realv unscale;
    const realv reach = SEL(clshade_pow2_scaled3(lt[LIGHT_POSITION] - px * w, lt[LIGHT_POSITION + 1] - py * w,
                                                 lt[LIGHT_POSITION + 2] - pz * w, &Lx, &Ly, &Lz, &unscale)
                            > GEOM_EPS, 1, 0);
    Lx = SEL(reach > 0, Lx, 0); Ly = SEL(reach > 0, Ly, 0); Lz = SEL(reach > 0, Lz, 1);   /* a finite stand-in */
    const realv l2 = Lx * Lx + Ly * Ly + Lz * Lz;
    /* no direction to the light: at the point L = N (cos 1), a directional light's L is zero (cos 0) */
    const realv cos_ln = SEL(reach > 0, (Lx * Nx + Ly * Ny + Lz * Nz) / R_SQRT(n2 * l2),
                             kind == KIND_DIRECTIONAL ? 0 : 1);
    realv d = RV(0);
#ifdef NO_ATTENUATION
    const int reads_d = with_range || kind == KIND_SPOT || kind == KIND_ANY;
#else
    const int reads_d = 1;
#endif
    if (reads_d) {
        const realv l = R_SQRT(l2);
        d = reach * l * unscale;
        if (kind == KIND_SPOT || kind == KIND_ANY) {
            /* the cone test's unit L; at the point, L = N */
            const realv inv_l = RV(1) / l, inv_n = RV(1) / R_SQRT(n2);
            Lx = SEL(reach > 0, Lx * inv_l, Nx * inv_n);
            Ly = SEL(reach > 0, Ly * inv_l, Ny * inv_n);
            Lz = SEL(reach > 0, Lz * inv_l, Nz * inv_n);
        }
    }
#else
    const realv d = clshade_unit3(lt[LIGHT_POSITION] - px * w, lt[LIGHT_POSITION + 1] - py * w,
                                  lt[LIGHT_POSITION + 2] - pz * w, &Lx, &Ly, &Lz);
    if (kind != KIND_DIRECTIONAL) {
        Lx = SEL(d > 0, Lx, Nx); Ly = SEL(d > 0, Ly, Ny); Lz = SEL(d > 0, Lz, Nz);   /* light at the point: L = N */
    }
#endif

    realv att = RV(1);
#ifndef NO_ATTENUATION
    if (kind != KIND_DIRECTIONAL) {
        const realv a = RV(1) / R_MAX(lt[LIGHT_ATTENUATION] + d * lt[LIGHT_ATTENUATION + 1]
                                      + d * d * lt[LIGHT_ATTENUATION + 2], RV(ATT_MIN_DENOM));
        att = (w != (real)0) ? a : RV(1);
    }
#endif

    realv spot = RV(1);
    if (kind == KIND_SPOT || kind == KIND_ANY) {
        const realv cos_phi = -(Lx * lt[LIGHT_DIRECTION] + Ly * lt[LIGHT_DIRECTION + 1]
                                + Lz * lt[LIGHT_DIRECTION + 2]);
        const realv s = SEL(cos_phi >= lt[LIGHT_COS_CUTOFF] - SPOT_EDGE_EPS,
                            clshade_pow01(clshade_clamp01(cos_phi), RV(lt[LIGHT_EXPONENT])), 0);
        spot = (kind == KIND_SPOT || lt[LIGHT_IS_SPOT] != (real)0) ? s : RV(1);
    }

    realv win = RV(1);
    if (with_range && kind != KIND_DIRECTIONAL) {
        const real range = lt[LIGHT_RANGE];
        const realv q = d / R_MAX(range, GEOM_EPS);
        const realv q2 = q * q;
        const realv t = clshade_clamp01(RV(1) - q2 * q2);
        win = (range > (real)0) ? t * t : RV(1);
    }

#ifdef CLSHADE_COSINE_ONLY
    const realv LdotN = cos_ln;
#else
    const realv LdotN = Lx * Nx + Ly * Ny + Lz * Nz;
#endif
#ifdef TOON
    realv kd_term = RV(0);       /* below every band (L.N < lowest edge): 0 */
    for (int i = 0; i < n_toon_bands; ++i)
        kd_term = SEL(LdotN >= toon_bands[i], toon_bands[i], kd_term);
#else
    const realv kd_term = clshade_clamp01(LdotN);
#endif

#ifndef NO_SPECULAR
    realv ks_term;
#ifdef SPECULAR_PHONG
    {
        const realv Rx = RV(2) * LdotN * Nx - Lx;
        const realv Ry = RV(2) * LdotN * Ny - Ly;
        const realv Rz = RV(2) * LdotN * Nz - Lz;
        ks_term = clshade_pow01(clshade_clamp01(Rx * Ex + Ry * Ey + Rz * Ez), shininess);
    }
#else
    {
        const realv hx = Lx + Ex, hy = Ly + Ey, hz = Lz + Ez;
        const realv hm = R_MAX(R_FABS(hx), R_MAX(R_FABS(hy), R_FABS(hz)));
        realv Hx, Hy, Hz;
        clshade_unit3(hx, hy, hz, &Hx, &Hy, &Hz);
        const realv k = clshade_pow01(clshade_clamp01(Nx * Hx + Ny * Hy + Nz * Hz), shininess);
        ks_term = SEL(hm > HALF_EPS, k, 0);   /* L = -E: half vector undefined, no specular */
    }
#endif
    ks_term = SEL(LdotN > 0, ks_term, 0);
#endif

    const realv s = has_normal * att * spot * win;
#ifndef NO_AMBIENT
    if (with_range) {          /* ambient of a range-limited light, windowed too */
        acc[0] += win * lt[LIGHT_AMBIENT];
        acc[1] += win * lt[LIGHT_AMBIENT + 1];
        acc[2] += win * lt[LIGHT_AMBIENT + 2];
    }
#endif
    const realv sd = s * kd_term;
    acc[3] += sd * lt[LIGHT_DIFFUSE];
    acc[4] += sd * lt[LIGHT_DIFFUSE + 1];
    acc[5] += sd * lt[LIGHT_DIFFUSE + 2];
#ifndef NO_SPECULAR
    const realv ss = s * ks_term;
    acc[6] += ss * lt[LIGHT_SPECULAR];
    acc[7] += ss * lt[LIGHT_SPECULAR + 1];
    acc[8] += ss * lt[LIGHT_SPECULAR + 2];
#endif
}

/* The material of VW points with material indices mat[0 .. VW) (clamped to
 * >= 0): one load when they share it, else a gather. */
CLSHADE_INLINE clshade_material clshade_load_material(__global const real *materials, const int *mat)
{
    clshade_material m;
    int same = 1;
    CLSHADE_UNROLL
    for (int j = 1; j < VW; ++j) same &= mat[j] == mat[0];
    if (same) {                 /* the common case: MATERIAL_USED loads, broadcast */
        __global const real *rec = materials + mat[0] * MATERIAL_STRIDE;
        m.shininess = RV(rec[MATERIAL_SHININESS]);
        m.alpha = RV(rec[MATERIAL_ALPHA]);
        CLSHADE_UNROLL
        for (int c = 0; c < 3; ++c) {
            m.ka[c] = RV(rec[MATERIAL_KA + c]);
            m.kd[c] = RV(rec[MATERIAL_KD + c]);
            m.ks[c] = RV(rec[MATERIAL_KS + c]);
        }
        return m;
    }
    real v[VW][MATERIAL_USED];
    CLSHADE_UNROLL
    for (int j = 0; j < VW; ++j) {
        __global const real *rec = materials + mat[j] * MATERIAL_STRIDE;
        CLSHADE_UNROLL
        for (int c = 0; c < MATERIAL_USED; ++c) v[j][c] = rec[c];
    }
#if VW == 1
#define LANES(c) (v[0][c])
#else
#define CLSHADE_GATHER_LANE(j, c) v[j][c]
#define LANES(c) ((realv)(CLSHADE_LANES(CLSHADE_GATHER_LANE, c)))
#endif
    m.shininess = LANES(MATERIAL_SHININESS);
    m.alpha = LANES(MATERIAL_ALPHA);
    CLSHADE_UNROLL
    for (int c = 0; c < 3; ++c) {
        m.ka[c] = LANES(MATERIAL_KA + c);
        m.kd[c] = LANES(MATERIAL_KD + c);
        m.ks[c] = LANES(MATERIAL_KS + c);
    }
#undef LANES
    return m;
}

#ifdef SHADOWS
/* shadow maps, looked up where each light is evaluated (kernels/shadow.h) */
#include "shadow.h"
#endif

/* The lighting of VW eye-space points (px, py, pz) with normals (nx, ny, nz)
 * (any length) and materials m, by every light of `lights` and by the extra
 * lights extra_ids[extra_begin .. extra_end).  Writes R, G, B, A to out[0..3]. */
CLSHADE_INLINE void clshade_light(realv px, realv py, realv pz,
                          realv nx, realv ny, realv nz,
                          const clshade_material *m, LIGHTING_PARAMS,
                          __global const int *extra_ids, int extra_begin, int extra_end,
                          realv *out)
{
    realv Nx, Ny, Nz;
#ifdef CLSHADE_COSINE_ONLY
    /* the normal scaled by a power of two, not to unit length: the terms read cos(N, L) only */
    realv unscale;          /* not read: no length of N is */
    const realv has_normal = SEL(clshade_pow2_scaled3(nx, ny, nz, &Nx, &Ny, &Nz, &unscale) > GEOM_EPS, 1, 0);
    Nx = SEL(has_normal > 0, Nx, 0); Ny = SEL(has_normal > 0, Ny, 0); Nz = SEL(has_normal > 0, Nz, 1);
    const realv n2 = Nx * Nx + Ny * Ny + Nz * Nz;
#else
    const realv has_normal = SEL(clshade_unit3(nx, ny, nz, &Nx, &Ny, &Nz) > 0, 1, 0);
    const realv n2 = RV(1);
#endif

    realv Ex, Ey, Ez;
#ifdef VIEWER_AT_INFINITY
    /* orthographic camera: every view ray runs along -z, so the direction to
     * the viewer is +z everywhere (the viewer at infinity) */
    Ex = RV(0); Ey = RV(0); Ez = RV(1);
#else
    const realv e_len = clshade_unit3(-px, -py, -pz, &Ex, &Ey, &Ez);
    Ex = SEL(e_len > 0, Ex, Nx); Ey = SEL(e_len > 0, Ey, Ny); Ez = SEL(e_len > 0, Ez, Nz);   /* point at the eye: look along N */
#endif

    const realv shininess = m->shininess;
    realv acc[9];
    CLSHADE_UNROLL
    for (int j = 0; j < 9; ++j) acc[j] = RV(0);

#ifdef NO_RANGE
#define MAIN_RANGE 0
#else
#define MAIN_RANGE 1
#endif
#ifdef SHADOWS
    clshade_shadowed_lights(px, py, pz, Nx, Ny, Nz, has_normal, Ex, Ey, Ez, shininess, n_lights, lights,
                            n_toon_bands, toon_bands, shadows, shadow_maps, acc);
#elif defined(N_DIR) && defined(N_POINT) && defined(N_SPOT)
#pragma unroll
    for (int k = 0; k < N_DIR; ++k)
        clshade_light_term(KIND_DIRECTIONAL, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, n2, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, n_toon_bands, toon_bands, acc);
#pragma unroll
    for (int k = N_DIR; k < N_DIR + N_POINT; ++k)
        clshade_light_term(KIND_POINT, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, n2, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, n_toon_bands, toon_bands, acc);
#pragma unroll
    for (int k = N_DIR + N_POINT; k < N_DIR + N_POINT + N_SPOT; ++k)
        clshade_light_term(KIND_SPOT, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, n2, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, n_toon_bands, toon_bands, acc);
#else
    for (int k = 0; k < n_lights; ++k)
        clshade_light_term(KIND_ANY, MAIN_RANGE, px, py, pz, Nx, Ny, Nz, has_normal, n2, Ex, Ey, Ez, shininess,
                           lights + k * LIGHT_STRIDE, n_toon_bands, toon_bands, acc);
#endif

    for (int j = extra_begin; j < extra_end; ++j) {
        const int k = extra_ids[j];
        clshade_light_term(KIND_ANY, 1, px, py, pz, Nx, Ny, Nz, has_normal, n2, Ex, Ey, Ez, shininess,
                           extra_lights + k * LIGHT_STRIDE, n_toon_bands, toon_bands, acc);
    }
    CLSHADE_UNROLL
    for (int c = 0; c < 3; ++c) {
        /* the terms a specialised kernel knows to be zero are left out, not added as zeros
         * (x + 0 is not x for x = -0, so the compiler keeps such an addition) */
#ifdef NO_AMBIENT
        const realv ambient_light = RV(0);
#elif defined(NO_RANGE) && !defined(TILED)
        const realv ambient_light = RV(ambient[c]);      /* only range-limited lights add to acc[0..2] */
#else
        const realv ambient_light = ambient[c] + acc[c];
#endif
#ifdef NO_SPECULAR
        out[c] = m->ka[c] * ambient_light + m->kd[c] * acc[3 + c];
#else
        out[c] = m->ka[c] * ambient_light + m->kd[c] * acc[3 + c] + m->ks[c] * acc[6 + c];
#endif
    }
    out[3] = m->alpha;
}

/* RGBA colour i of an interleaved array (4 reals each), read and written as
 * element accesses, which LLVM merges into vector ones: PoCL 3.0's
 * vload4/vstore4 are out-of-line calls. */
CLSHADE_INLINE real4 clshade_load_rgba(__global const real *colors, size_t i)
{
#ifdef CLSHADE_PORTABLE
    return vload4(i, colors);
#else
    __global const real *p = colors + 4 * i;
    return (real4)(p[0], p[1], p[2], p[3]);
#endif
}

CLSHADE_INLINE void clshade_put_rgba(__global real *colors, size_t i, real4 c)
{
#ifdef CLSHADE_PORTABLE
    vstore4(c, i, colors);
#else
    __global real *p = colors + 4 * i;
    p[0] = c.x; p[1] = c.y; p[2] = c.z; p[3] = c.w;
#endif
}

/* Streaming stores of the colour image (Target.stream_stores: -DCLSHADE_STREAM_STORES; the
 * pixel kernels ask for them with CLSHADE_IMAGE_OUTPUT before including this file): clang's
 * non-temporal stores, which write whole cache lines to memory without reading them first
 * and without evicting what the cache holds.  A frame's colour image (33 MB at 1920x1080)
 * is larger than the cache and not read again by the kernel; the per-point colours of
 * Gouraud and flat shading are read right after by the resolve kernels and keep plain
 * stores.  Only where 16 points' colours are stored at once (VW >= 16: four whole lines):
 * with 8 points per work-item PoCL 3.0's kernel took 5x the time of plain stores on an AMD
 * Zen 4 (66 against 13.4 ms, 1080p, one light), as fast as plain ones at 16 (docs/devices.md). */
#if defined(CLSHADE_STREAM_STORES) && defined(CLSHADE_IMAGE_OUTPUT) && defined(__clang__) && VW >= 16
#define CLSHADE_STREAMING 1
#define CLSHADE_STREAM(value, pointer) __builtin_nontemporal_store((value), (pointer))
#else
#define CLSHADE_STREAMING 0
#endif
#if defined(CLSHADE_EXPECT_STREAMING) && defined(CLSHADE_IMAGE_OUTPUT) && !CLSHADE_STREAMING
/* tests/test_target.py builds with this to show that the streaming stores are compiled in */
#error "CLSHADE_EXPECT_STREAMING: this build of the image kernels has no streaming stores"
#endif

#if VW >= 8
/* Store 8 points' colours as RGBA interleaved (32 reals from out). */
#ifndef CLSHADE_DOUBLE
CLSHADE_INLINE void clshade_store_rgba8(__global real *out, float8 r, float8 g, float8 b, float8 a)
{
    /* The 4 x 8 -> 8 x 4 transpose in two rounds of swizzles that stay within
     * 128-bit halves, which LLVM emits as unpack and shuffle instructions:
     * first (r, g) and (b, a) pairs, then whole pixels, two per 8-vector
     * (points j and j + 4).  Written lane by lane, the same transpose took
     * twice the shuffles (one-light kernel 13% slower); general shuffle2()
     * calls cost about as much as the rest of that kernel. */
    const float8 rg_lo = (float8)(r.s0, g.s0, r.s1, g.s1, r.s4, g.s4, r.s5, g.s5);
    const float8 rg_hi = (float8)(r.s2, g.s2, r.s3, g.s3, r.s6, g.s6, r.s7, g.s7);
    const float8 ba_lo = (float8)(b.s0, a.s0, b.s1, a.s1, b.s4, a.s4, b.s5, a.s5);
    const float8 ba_hi = (float8)(b.s2, a.s2, b.s3, a.s3, b.s6, a.s6, b.s7, a.s7);
    const float8 p04 = (float8)(rg_lo.s01, ba_lo.s01, rg_lo.s45, ba_lo.s45);
    const float8 p15 = (float8)(rg_lo.s23, ba_lo.s23, rg_lo.s67, ba_lo.s67);
    const float8 p26 = (float8)(rg_hi.s01, ba_hi.s01, rg_hi.s45, ba_hi.s45);
    const float8 p37 = (float8)(rg_hi.s23, ba_hi.s23, rg_hi.s67, ba_hi.s67);
#if CLSHADE_STREAMING
    __global float4 *o = (__global float4 *)out;
    CLSHADE_STREAM(p04.lo, o + 0); CLSHADE_STREAM(p15.lo, o + 1); CLSHADE_STREAM(p26.lo, o + 2);
    CLSHADE_STREAM(p37.lo, o + 3); CLSHADE_STREAM(p04.hi, o + 4); CLSHADE_STREAM(p15.hi, o + 5);
    CLSHADE_STREAM(p26.hi, o + 6); CLSHADE_STREAM(p37.hi, o + 7);
#elif defined(CLSHADE_PORTABLE)
    vstore4(p04.lo, 0, out); vstore4(p15.lo, 1, out); vstore4(p26.lo, 2, out); vstore4(p37.lo, 3, out);
    vstore4(p04.hi, 4, out); vstore4(p15.hi, 5, out); vstore4(p26.hi, 6, out); vstore4(p37.hi, 7, out);
#else
    __global float4 *o = (__global float4 *)out;
    o[0] = p04.lo; o[1] = p15.lo; o[2] = p26.lo; o[3] = p37.lo;
    o[4] = p04.hi; o[5] = p15.hi; o[6] = p26.hi; o[7] = p37.hi;
#endif
}
#else
CLSHADE_INLINE void clshade_store_rgba8(__global real *out, double8 r, double8 g, double8 b, double8 a)
{
    /* one 4-vector per point, from the lanes of the channel vectors */
#define RGBA4(j) ((double4)(r.s##j, g.s##j, b.s##j, a.s##j))
#if CLSHADE_STREAMING
    __global double4 *o = (__global double4 *)out;
    CLSHADE_STREAM(RGBA4(0), o + 0); CLSHADE_STREAM(RGBA4(1), o + 1); CLSHADE_STREAM(RGBA4(2), o + 2);
    CLSHADE_STREAM(RGBA4(3), o + 3); CLSHADE_STREAM(RGBA4(4), o + 4); CLSHADE_STREAM(RGBA4(5), o + 5);
    CLSHADE_STREAM(RGBA4(6), o + 6); CLSHADE_STREAM(RGBA4(7), o + 7);
#elif defined(CLSHADE_PORTABLE)
    vstore4(RGBA4(0), 0, out); vstore4(RGBA4(1), 1, out); vstore4(RGBA4(2), 2, out); vstore4(RGBA4(3), 3, out);
    vstore4(RGBA4(4), 4, out); vstore4(RGBA4(5), 5, out); vstore4(RGBA4(6), 6, out); vstore4(RGBA4(7), 7, out);
#else
    __global double4 *o = (__global double4 *)out;
    o[0] = RGBA4(0); o[1] = RGBA4(1); o[2] = RGBA4(2); o[3] = RGBA4(3);
    o[4] = RGBA4(4); o[5] = RGBA4(5); o[6] = RGBA4(6); o[7] = RGBA4(7);
#endif
#undef RGBA4
}
#endif
#endif

/* Store VW points' colours as RGBA interleaved (4 * VW reals from out).
 * With CLSHADE_LANEWISE_STORES (Target.for_device's Oclgrind target), each
 * lane's four reals are stored one by one: Oclgrind 21.10's uninitialised-
 * value check crashes on the transposing shuffles below, or reports lanes
 * of them uninitialised that are not (docs/devices.md); the same values. */
#if VW > 1 && defined(CLSHADE_LANEWISE_STORES)
#define CLSHADE_PUT_LANE(j, p) (p[4 * (j)] = CLSHADE_S##j(r), p[4 * (j) + 1] = CLSHADE_S##j(g), \
                                p[4 * (j) + 2] = CLSHADE_S##j(b), p[4 * (j) + 3] = CLSHADE_S##j(a))
#endif
CLSHADE_INLINE void clshade_store_rgba(__global real *out, realv r, realv g, realv b, realv a)
{
#if VW == 1
    clshade_put_rgba(out, 0, (real4)(r, g, b, a));
#elif defined(CLSHADE_LANEWISE_STORES)
    CLSHADE_LANES(CLSHADE_PUT_LANE, out);
#elif VW == 4
    clshade_put_rgba(out, 0, (real4)(r.s0, g.s0, b.s0, a.s0));
    clshade_put_rgba(out, 1, (real4)(r.s1, g.s1, b.s1, a.s1));
    clshade_put_rgba(out, 2, (real4)(r.s2, g.s2, b.s2, a.s2));
    clshade_put_rgba(out, 3, (real4)(r.s3, g.s3, b.s3, a.s3));
#elif VW == 8
    clshade_store_rgba8(out, r, g, b, a);
#else
    /* two 8-point halves */
    clshade_store_rgba8(out, r.lo, g.lo, b.lo, a.lo);
    clshade_store_rgba8(out + 32, r.hi, g.hi, b.hi, a.hi);
#endif
}

#endif /* CLSHADE_LIGHTING_H */
