/* shade.c: the per-pixel lighting of kernels/lighting.h in C with OpenMP.
 *
 * The benchmark's estimate of what this CPU can do with the same maths:
 * compiled at bench time with the system compiler (-O3 -march=native
 * -fopenmp; a second build adds -ffast-math), one thread per core, the pixel
 * loop vectorised by the compiler ("omp parallel for simd").  Same inputs as
 * the shade_pixels kernel: SoA G-buffer planes, material index plane (-1 =
 * background), the packed light / product / material records (strides 16, 9,
 * 4), RGBA float output.  Blinn specular; the same guards as lighting.h.
 *
 * -DKERNEL_POW replaces powf by the kernel's own log2/exp2 polynomials
 * (kernels/lighting.h, clshade_log2f and clshade_exp2f, ported line for
 * line): the same maths as the float kernel, with no call left in the loop
 * for the vectoriser to stop at, and no -ffast-math needed.
 */
#include <math.h>
#include <stdint.h>
#include <string.h>

/* add_light must inline into the simd loop or the loop does not vectorise;
 * with the pow polynomial it grows past gcc's inlining limits. */
#if defined(__GNUC__)
#define ALWAYS_INLINE __attribute__((always_inline))
#else
#define ALWAYS_INLINE
#endif

#define LIGHT_STRIDE 16
#define PRODUCT_STRIDE 9
#define MATERIAL_STRIDE 4
#define GEOM_EPS 1e-30f
#define HALF_EPS 1e-6f

#ifdef KERNEL_POW
/* Selects instead of fmaxf/fminf: gcc vectorises fmaxf only under
 * -ffinite-math-only (its NaN rule is not maxps'); the inputs are finite,
 * so both give the same values. */
#define FMAX(a, b) ((a) > (b) ? (a) : (b))
#define FMIN(a, b) ((a) < (b) ? (a) : (b))
#else
#define FMAX fmaxf
#define FMIN fminf
#endif

static inline ALWAYS_INLINE float unit3(float x, float y, float z, float *ux, float *uy, float *uz)
{
    float m = FMAX(fabsf(x), FMAX(fabsf(y), fabsf(z)));
    int ok = m > GEOM_EPS;
    float s = ok ? m : 1.0f;
    x /= s; y /= s; z /= s;
    float l = sqrtf(x * x + y * y + z * z);
    /* divide unconditionally, then select: a division under a condition is a
     * branch to a vectoriser that must keep IEEE exception flags */
    const float inv_l = 1.0f / (ok ? l : 1.0f);
    const float inv = ok ? inv_l : 0.0f;
    *ux = x * inv; *uy = y * inv; *uz = z * inv;
    return ok ? m * l : 0.0f;
}

#ifdef KERNEL_POW
static inline ALWAYS_INLINE int32_t as_int(float x) { int32_t i; memcpy(&i, &x, 4); return i; }
static inline ALWAYS_INLINE float as_float(int32_t i) { float x; memcpy(&x, &i, 4); return x; }

/* clshade_log2f: exponent from the bits, mantissa by 2 atanh(s) to s^11. */
static inline ALWAYS_INLINE float kernel_log2f(float x)
{
    const int32_t bits = as_int(x);
    int32_t e = ((bits >> 23) & 0xff) - 127;
    float m = as_float((bits & 0x007fffff) | 0x3f800000);
    const int big = m > 1.41421356f;
    m = big ? m * 0.5f : m;
    e += big;
    const float s = (m - 1.0f) / (m + 1.0f);
    const float s2 = s * s;
    const float series = s * (2.0f + s2 * (0.666666667f + s2 * (0.4f + s2 * (0.285714286f
                         + s2 * (0.222222222f + s2 * 0.181818182f)))));
    return (float)e + series * 1.44269504f;
}

/* clshade_exp2f for y <= 0: 2^n from the bits, e^f by Taylor to degree 7.
 * The kernel clamps y to -127 before the conversion; here n is clamped
 * after it (gcc will not vectorise a float clamp feeding a conversion).  The
 * values agree: below -126 the result is 0 either way, and y = shininess *
 * log2(x >= 1e-30) stays far inside int range. */
static inline ALWAYS_INLINE float kernel_exp2f(float y)
{
    int32_t ni = (int32_t)(y - 0.5f);
    ni = ni < -127 ? -127 : ni;
    const float n = (float)ni;
    const float yc = y < -127.0f ? -127.0f : y;
    const float f = (yc - n) * 0.693147181f;
    const float p = 1.0f + f * (1.0f + f * (0.5f + f * (0.166666667f + f * (0.0416666667f
                    + f * (0.00833333333f + f * (0.00138888889f + f * 0.000198412698f))))));
    const float scale = as_float((ni + 127) << 23);
    return y < -126.0f ? 0.0f : p * scale;
}

static inline ALWAYS_INLINE float powf_(float x, float y) { return kernel_exp2f(y * kernel_log2f(FMAX(x, 1e-30f))); }
#else
static inline ALWAYS_INLINE float powf_(float x, float y) { return powf(x, y); }
#endif

static inline ALWAYS_INLINE float pow01(float x, float y)
{
    if (y == 0.0f) return 1.0f;
    return x > 0.0f ? powf_(x, y) : 0.0f;
}

static inline ALWAYS_INLINE float clamp01(float x) { return FMIN(FMAX(x, 0.0f), 1.0f); }

/* One light record, unpacked (layout in kernels/lighting.h). */
typedef struct {
    float w, x, y, z;           /* position (w = 1) or direction (w = 0) */
    float kc, kl, kq;           /* attenuation */
    float dx, dy, dz, cosc, sexp;   /* spot direction, cos(cutoff), exponent */
    int is_spot;
} light_t;

/* One light's contribution at one point (eye-space position p, unit normal
 * n, unit eye vector e), with pr the light x material products (ambient,
 * diffuse, specular rgb), added to *r, *g, *b. */
static inline ALWAYS_INLINE void add_light(const light_t *L, const int is_spot, const float *pr, float px, float py, float pz,
                             float nx, float ny, float nz, float ex, float ey, float ez,
                             float has_normal, float shininess, float *r, float *g, float *b)
{
    float Lx, Ly, Lz;
    const float d = unit3(L->x - px * L->w, L->y - py * L->w, L->z - pz * L->w, &Lx, &Ly, &Lz);
    const int far = d > 0.0f;
    Lx = far ? Lx : nx; Ly = far ? Ly : ny; Lz = far ? Lz : nz;
    const float att_pos = 1.0f / FMAX(L->kc + d * L->kl + d * d * L->kq, 1e-6f);
    const float att = (L->w != 0.0f) ? att_pos : 1.0f;
    float spot = 1.0f;
    if (is_spot) {         /* a constant in each of the caller's loops */
        const float cos_phi = -(Lx * L->dx + Ly * L->dy + Lz * L->dz);
        spot = (cos_phi >= L->cosc - 1e-6f) ? pow01(clamp01(cos_phi), L->sexp) : 0.0f;
    }
    const float ldotn = Lx * nx + Ly * ny + Lz * nz;
    const float kd = clamp01(ldotn);
    const float hx = Lx + ex, hy = Ly + ey, hz = Lz + ez;
    const float hm = FMAX(fabsf(hx), FMAX(fabsf(hy), fabsf(hz)));
    float Hx, Hy, Hz;
    unit3(hx, hy, hz, &Hx, &Hy, &Hz);
    const float ndoth = clamp01(nx * Hx + ny * Hy + nz * Hz);
    const float pw_any = powf_(ndoth, shininess);
    const float pw = shininess == 0.0f ? 1.0f : (ndoth > 0.0f ? pw_any : 0.0f);
    const float ks = (ldotn > 0.0f && hm > HALF_EPS) ? pw : 0.0f;
    const float s = has_normal * att * spot;
    *r += pr[0] + s * (pr[3] * kd + pr[6] * ks);
    *g += pr[1] + s * (pr[4] * kd + pr[7] * ks);
    *b += pr[2] + s * (pr[5] * kd + pr[8] * ks);
}

#define CHUNK 256

/* Pixels in chunks of CHUNK, one chunk per OpenMP iteration; inside a chunk
 * the light loop is outside and every pixel loop is a plain loop the
 * compiler can vectorise (branches become selects). */
void shade_pixels(int n_pixels, const float *restrict position, const float *restrict normal,
                  const int *restrict material, float bg_r, float bg_g, float bg_b, float bg_a,
                  int n_lights, const float *restrict lights, const float *restrict products,
                  const float *restrict materials, float *restrict color)
{
    const long n = n_pixels;
    const long n_chunks = (n + CHUNK - 1) / CHUNK;
#pragma omp parallel for schedule(static)
    for (long c = 0; c < n_chunks; ++c) {
        const long i0 = c * CHUNK;
        const int m = (int)((n - i0) < CHUNK ? (n - i0) : CHUNK);
        float Nx[CHUNK], Ny[CHUNK], Nz[CHUNK], Ex[CHUNK], Ey[CHUNK], Ez[CHUNK];
        float P[3][CHUNK], hasn[CHUNK], R[CHUNK], G[CHUNK], B[CHUNK], shin[CHUNK];
        int mat[CHUNK];
        int first_mat = -1, uniform = 1;
        for (int j = 0; j < m; ++j) {
            const long i = i0 + j;
            mat[j] = material[i];
            P[0][j] = position[i]; P[1][j] = position[n + i]; P[2][j] = position[2 * n + i];
            float nx, ny, nz, ex, ey, ez;
            const float nl = unit3(normal[i], normal[n + i], normal[2 * n + i], &nx, &ny, &nz);
            const float el = unit3(-P[0][j], -P[1][j], -P[2][j], &ex, &ey, &ez);
            Nx[j] = nx; Ny[j] = ny; Nz[j] = nz;
            Ex[j] = el > 0.0f ? ex : nx; Ey[j] = el > 0.0f ? ey : ny; Ez[j] = el > 0.0f ? ez : nz;
            hasn[j] = nl > 0.0f ? 1.0f : 0.0f;
            R[j] = 0.0f; G[j] = 0.0f; B[j] = 0.0f;
        }
        for (int j = 0; j < m; ++j) {
            if (mat[j] < 0) continue;
            if (first_mat < 0) first_mat = mat[j];
            else if (mat[j] != first_mat) uniform = 0;
        }
        if (first_mat < 0) first_mat = 0;
        for (int j = 0; j < m; ++j) shin[j] = materials[(mat[j] < 0 ? 0 : mat[j]) * MATERIAL_STRIDE];
        for (int k = 0; k < n_lights; ++k) {
            const float *lt = lights + k * LIGHT_STRIDE;
            const light_t L = {lt[3], lt[0], lt[1], lt[2], lt[9], lt[10], lt[11],
                               lt[4], lt[5], lt[6], lt[7], lt[8], lt[12] != 0.0f};
            const float *pu = products + (first_mat * n_lights + k) * PRODUCT_STRIDE;
            float u[9];
            for (int q = 0; q < 9; ++q) u[q] = pu[q];
            if (uniform && !L.is_spot) {      /* the common loop, with no spot branch in it */
#pragma omp simd
                for (int j = 0; j < m; ++j)   /* HOT LOOP (c_shade.py reads this marker) */
                    add_light(&L, 0, u, P[0][j], P[1][j], P[2][j], Nx[j], Ny[j], Nz[j], Ex[j], Ey[j], Ez[j],
                              hasn[j], shin[j], R + j, G + j, B + j);
            } else if (uniform) {
#pragma omp simd
                for (int j = 0; j < m; ++j)
                    add_light(&L, 1, u, P[0][j], P[1][j], P[2][j], Nx[j], Ny[j], Nz[j], Ex[j], Ey[j], Ez[j],
                              hasn[j], shin[j], R + j, G + j, B + j);
            } else {
                for (int j = 0; j < m; ++j) {
                    const int mj = mat[j] < 0 ? 0 : mat[j];
                    add_light(&L, L.is_spot, products + (mj * n_lights + k) * PRODUCT_STRIDE, P[0][j], P[1][j], P[2][j],
                              Nx[j], Ny[j], Nz[j], Ex[j], Ey[j], Ez[j], hasn[j], shin[j], R + j, G + j, B + j);
                }
            }
        }
        for (int j = 0; j < m; ++j) {
            const long i = i0 + j;
            const int bgp = mat[j] < 0;
            const float alpha = materials[(bgp ? 0 : mat[j]) * MATERIAL_STRIDE + 1];
            color[4 * i + 0] = bgp ? bg_r : R[j];
            color[4 * i + 1] = bgp ? bg_g : G[j];
            color[4 * i + 2] = bgp ? bg_b : B[j];
            color[4 * i + 3] = bgp ? bg_a : alpha;
        }
    }
}

int omp_threads(void)
{
    int t = 1;
#pragma omp parallel
    {
#pragma omp single
        {
#ifdef _OPENMP
            extern int omp_get_num_threads(void);
            t = omp_get_num_threads();
#endif
        }
    }
    return t;
}
