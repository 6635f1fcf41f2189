/* shade.c: the per-pixel lighting of kernels/lighting.h in C with OpenMP.
 *
 * The benchmark's estimate of what this CPU can do with the same maths:
 * compiled at bench time with the system compiler (-O3 -march=native
 * -fopenmp; a second build adds -ffast-math), one thread per core, the pixel
 * loop vectorised by the compiler ("omp parallel for simd").  Same inputs as
 * the shade_pixels kernel: SoA G-buffer planes, material index plane (-1 =
 * background), the packed light / product / material records (strides 16, 9,
 * 4), RGBA float output.  Blinn specular; the same guards as lighting.h.
 */
#include <math.h>

#define LIGHT_STRIDE 16
#define PRODUCT_STRIDE 9
#define MATERIAL_STRIDE 4
#define GEOM_EPS 1e-30f
#define HALF_EPS 1e-6f

static inline float unit3(float x, float y, float z, float *ux, float *uy, float *uz)
{
    float m = fmaxf(fabsf(x), fmaxf(fabsf(y), fabsf(z)));
    int ok = m > GEOM_EPS;
    float s = ok ? m : 1.0f;
    x /= s; y /= s; z /= s;
    float l = sqrtf(x * x + y * y + z * z);
    float inv = ok ? 1.0f / l : 0.0f;
    *ux = x * inv; *uy = y * inv; *uz = z * inv;
    return ok ? m * l : 0.0f;
}

static inline float pow01(float x, float y)
{
    if (y == 0.0f) return 1.0f;
    return x > 0.0f ? powf(x, y) : 0.0f;
}

static inline float clamp01(float x) { return fminf(fmaxf(x, 0.0f), 1.0f); }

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
static inline void add_light(const light_t *L, const float *pr, float px, float py, float pz,
                             float nx, float ny, float nz, float ex, float ey, float ez,
                             float has_normal, float shininess, float *r, float *g, float *b)
{
    float Lx, Ly, Lz;
    const float d = unit3(L->x - px * L->w, L->y - py * L->w, L->z - pz * L->w, &Lx, &Ly, &Lz);
    const int far = d > 0.0f;
    Lx = far ? Lx : nx; Ly = far ? Ly : ny; Lz = far ? Lz : nz;
    const float att = (L->w != 0.0f) ? 1.0f / fmaxf(L->kc + d * L->kl + d * d * L->kq, 1e-6f) : 1.0f;
    float spot = 1.0f;
    if (L->is_spot) {
        const float cos_phi = -(Lx * L->dx + Ly * L->dy + Lz * L->dz);
        spot = (cos_phi >= L->cosc - 1e-6f) ? pow01(clamp01(cos_phi), L->sexp) : 0.0f;
    }
    const float ldotn = Lx * nx + Ly * ny + Lz * nz;
    const float kd = clamp01(ldotn);
    const float hx = Lx + ex, hy = Ly + ey, hz = Lz + ez;
    const float hm = fmaxf(fabsf(hx), fmaxf(fabsf(hy), fabsf(hz)));
    float Hx, Hy, Hz;
    unit3(hx, hy, hz, &Hx, &Hy, &Hz);
    const float ndoth = clamp01(nx * Hx + ny * Hy + nz * Hz);
    const float pw = shininess == 0.0f ? 1.0f : (ndoth > 0.0f ? powf(ndoth, shininess) : 0.0f);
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
            if (uniform) {
#pragma omp simd
                for (int j = 0; j < m; ++j)
                    add_light(&L, u, P[0][j], P[1][j], P[2][j], Nx[j], Ny[j], Nz[j], Ex[j], Ey[j], Ez[j],
                              hasn[j], shin[j], R + j, G + j, B + j);
            } else {
                for (int j = 0; j < m; ++j) {
                    const int mj = mat[j] < 0 ? 0 : mat[j];
                    add_light(&L, products + (mj * n_lights + k) * PRODUCT_STRIDE, P[0][j], P[1][j], P[2][j],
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
