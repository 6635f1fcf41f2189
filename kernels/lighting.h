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
 *
 * Build options (set by clshade.programs):
 *   CLSHADE_DOUBLE     real = double (needs cl_khr_fp64)
 *   CLSHADE_FAST       built with -cl-fast-relaxed-math: use exp2/log2 for powers
 *   SPECULAR_PHONG     reflect-vector specular instead of Blinn's half vector
 *   TOON               quantise L.N to the lower edge of its band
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

#define GEOM_EPS ((real)1e-30)
#define HALF_EPS ((real)1e-6)
#define SPOT_EDGE_EPS ((real)1e-6)
#define ATT_MIN_DENOM ((real)1e-6)

/* Record layouts, mirrored by clshade/packing.py. */
#define LIGHT_STRIDE 16   /* x y z w | dx dy dz cos_cutoff | exponent kc kl kq | is_spot range 0 0 */
#define PRODUCT_STRIDE 9  /* per (material, light): ka*Ia rgb | kd*Id rgb | ks*Is rgb */
#define MATERIAL_STRIDE 4 /* shininess alpha 0 0 */

/* The arguments every lighting kernel takes, in this order. */
#define LIGHTING_PARAMS                                                        \
    const int n_lights,                  /* lights in the scene */             \
    __global const real *lights,         /* n_lights * LIGHT_STRIDE, eye space */ \
    __global const real *products,       /* n_materials * n_lights * PRODUCT_STRIDE */ \
    __global const real *materials,      /* n_materials * MATERIAL_STRIDE */   \
    const int n_toon_bands,              /* entries in toon_bands */           \
    __global const real *toon_bands      /* band lower edges, ascending */

#define LIGHTING_ARGS n_lights, lights, products, materials, n_toon_bands, toon_bands

/* Unit vector of (x, y, z) that neither overflows nor underflows: divide by
 * the largest component first (a hand-written v * rsqrt(dot(v, v)) overflows
 * at 1e19 and loses denormals).  Returns the length, or 0 (and a zero vector)
 * when the vector is too short to have a direction. */
inline real clshade_unit3(real x, real y, real z, real *ux, real *uy, real *uz)
{
    real m = fmax(fabs(x), fmax(fabs(y), fabs(z)));
    if (!(m > GEOM_EPS)) {
        *ux = (real)0; *uy = (real)0; *uz = (real)0;
        return (real)0;
    }
    x /= m; y /= m; z /= m;
    real l = sqrt(x * x + y * y + z * z);
    *ux = x / l; *uy = y / l; *uz = z / l;
    return m * l;
}

/* x^y for x in [0, 1], y >= 0, with x^0 = 1 and 0^y = 0 for y > 0. */
inline real clshade_pow01(real x, real y)
{
    if (y == (real)0) return (real)1;
    if (!(x > (real)0)) return (real)0;
#ifdef CLSHADE_FAST
    return exp2(y * log2(x));
#else
    return pow(x, y);
#endif
}

inline real clshade_clamp01(real x) { return fmin(fmax(x, (real)0), (real)1); }

/* The lighting of one eye-space point (px, py, pz) with normal (nx, ny, nz)
 * (any length) and material index mat.  Writes RGBA to out[0..3]. */
inline void clshade_light(real px, real py, real pz,
                          real nx, real ny, real nz,
                          int mat, LIGHTING_PARAMS,
                          real *out)
{
    real Nx, Ny, Nz;
    int has_normal = clshade_unit3(nx, ny, nz, &Nx, &Ny, &Nz) > (real)0;

    real Ex, Ey, Ez;
    if (!(clshade_unit3(-px, -py, -pz, &Ex, &Ey, &Ez) > (real)0)) {
        Ex = Nx; Ey = Ny; Ez = Nz;       /* point at the eye: look along N */
    }

    __global const real *mrec = materials + mat * MATERIAL_STRIDE;
    const real shininess = mrec[0];
    real r = (real)0, g = (real)0, b = (real)0;

    for (int k = 0; k < n_lights; ++k) {
        __global const real *lt = lights + k * LIGHT_STRIDE;
        __global const real *pr = products + (mat * n_lights + k) * PRODUCT_STRIDE;

        /* ambient: neither attenuated nor cut by the spot cone */
        r += pr[0]; g += pr[1]; b += pr[2];
        if (!has_normal) continue;

        const real w = lt[3];
        real Lx, Ly, Lz;
        real d = clshade_unit3(lt[0] - px * w, lt[1] - py * w, lt[2] - pz * w,
                               &Lx, &Ly, &Lz);
        if (!(d > (real)0)) {
            Lx = Nx; Ly = Ny; Lz = Nz;   /* light at the point (or w = 0 with zero xyz) */
        }

        real att = (real)1;
        if (w != (real)0) {
            real denom = lt[9] + d * lt[10] + d * d * lt[11];
            att = (real)1 / fmax(denom, ATT_MIN_DENOM);
        }

        real spot = (real)1;
        if (lt[12] != (real)0) {
            real cos_phi = -(Lx * lt[4] + Ly * lt[5] + Lz * lt[6]);
            spot = (cos_phi >= lt[7] - SPOT_EDGE_EPS)
                 ? clshade_pow01(clshade_clamp01(cos_phi), lt[8]) : (real)0;
        }

        const real LdotN = Lx * Nx + Ly * Ny + Lz * Nz;
        real kd_term = clshade_clamp01(LdotN);
#ifdef TOON
        {
            real q = (real)0;    /* below every band (L.N < lowest edge): 0 */
            for (int i = 0; i < n_toon_bands; ++i)
                q = (LdotN >= toon_bands[i]) ? toon_bands[i] : q;
            kd_term = q;
        }
#endif

        real ks_term = (real)0;
        if (LdotN > (real)0) {
#ifdef SPECULAR_PHONG
            real Rx = (real)2 * LdotN * Nx - Lx;
            real Ry = (real)2 * LdotN * Ny - Ly;
            real Rz = (real)2 * LdotN * Nz - Lz;
            ks_term = clshade_pow01(clshade_clamp01(Rx * Ex + Ry * Ey + Rz * Ez), shininess);
#else
            real hx = Lx + Ex, hy = Ly + Ey, hz = Lz + Ez;
            real hm = fmax(fabs(hx), fmax(fabs(hy), fabs(hz)));
            if (hm > HALF_EPS) {           /* L = -E: half vector undefined, no specular */
                real Hx, Hy, Hz;
                clshade_unit3(hx, hy, hz, &Hx, &Hy, &Hz);
                ks_term = clshade_pow01(clshade_clamp01(Nx * Hx + Ny * Hy + Nz * Hz), shininess);
            }
#endif
        }

        const real s = att * spot;
        r += s * (pr[3] * kd_term + pr[6] * ks_term);
        g += s * (pr[4] * kd_term + pr[7] * ks_term);
        b += s * (pr[5] * kd_term + pr[8] * ks_term);
    }
    out[0] = r; out[1] = g; out[2] = b; out[3] = mrec[1];
}

#endif /* CLSHADE_LIGHTING_H */
