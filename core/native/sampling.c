/* The truncated Gaussian's rejection (core/sampling.py, Sampler._truncated).
 *
 * pse_reject_draw draws a block whole: numpy's standard normals (Generator(PCG64).standard_normal,
 * the same algorithm and, with the tables core/ziggurat.py reads from numpy, the same numbers), each
 * point tested against the ball and scaled as its three normals are drawn, then the rounds of
 * redraws from the same stream. numpy calls its bit generator through a pointer for every number
 * and the block is then read again to test and scale it; here the stream is inlined and the block
 * written once.
 *
 * pse_reject_scale and pse_reject_replace are the passes over a block numpy drew: in one pass over a
 * block of standard normals, find the points whose 3-vector leaves the ball |Z_J|^2 > limit and
 * scale every point by its sigma_J (numpy needs three passes: the squared norms, their indices and
 * the product); then, for each round of fresh draws, put them in place of the points still
 * outside, scaled, and keep those that are outside again (numpy needs five small passes a round).
 * The norm is summed (x x + y y) + z z, as mesh.squared_norms sums it, and each product is one
 * rounding, so the flagged points and the scaled values are numpy's bit for bit.
 */
#include <stdint.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* Version of the calling convention below. */
EXPORT int64_t pse_reject_version(void) { return 3; }

/* Z: n points of g control points (n x g x 3, row-major float64), scaled in place by sigma3 (3 g:
 * each sigma_J three times). out: the flat indices q g + j of the points with |Z_qj|^2 > limit
 * (before scaling), in increasing order; room for n g. Returns how many there are. */
EXPORT int64_t pse_reject_scale(int64_t n, int64_t g, double *Z, const double *sigma3, double limit,
                                int64_t *out)
{
    int64_t count = 0;
    for (int64_t q = 0; q < n; q++) {
        double *row = Z + q * g * 3;
        for (int64_t j = 0; j < g; j++) {
            const double x = row[3 * j], y = row[3 * j + 1], z = row[3 * j + 2];
            out[count] = q * g + j;
            count += (x * x + y * y) + z * z > limit;   /* branch-free: kept only when it counts */
        }
        /* A plain product over the row, in 128-bit vectors at most: the 512-bit ones would put
         * the core in its lower-clock AVX-512 state between the normal draws (measured on a Xeon:
         * a block's draws and passes took 0.7-1.0 ms more than its draws alone without them,
         * 1.5 ms with them). */
#if defined(__clang__)
#pragma clang loop vectorize_width(2) interleave_count(2)
#endif
        for (int64_t t = 0; t < 3 * g; t++)
            row[t] *= sigma3[t];
    }
    return count;
}

/* One round of redraws: the m points idx (flat indices q g + j into Z, as pse_reject_scale gives
 * them) take the fresh standard normals (m x 3) scaled by sigma3; the indices of those whose fresh
 * vector is outside the ball again are moved to the front of idx, in order. Returns how many. */
EXPORT int64_t pse_reject_replace(int64_t m, int64_t *idx, const double *fresh, double *Z, int64_t g,
                                  const double *sigma3, double limit)
{
    int64_t count = 0;
    for (int64_t i = 0; i < m; i++) {
        const int64_t p = idx[i], j = p % g;
        const double x = fresh[3 * i], y = fresh[3 * i + 1], z = fresh[3 * i + 2];
        Z[3 * p] = x * sigma3[3 * j];
        Z[3 * p + 1] = y * sigma3[3 * j + 1];
        Z[3 * p + 2] = z * sigma3[3 * j + 2];
        idx[count] = p;
        count += (x * x + y * y) + z * z > limit;
    }
    return count;
}

/* ---- numpy's standard normals ------------------------------------------------------------------ */

typedef double (*pse_math_fn)(double);

typedef struct {
    unsigned __int128 state, inc;
    const uint64_t *ki;         /* 256 fast-path bounds */
    const double *wi, *fi;      /* 256 widths / 2^52, 256 densities at the layers' edges */
    double r, inv_r;            /* where the tail starts, and 1 / r as numpy holds it */
    pse_math_fn exp, log1p;     /* the C library's, as numpy calls them */
} pse_normals;

/* PCG64: the 128-bit LCG stepped, then its XSL-RR output. */
static inline uint64_t pcg64_next(pse_normals *g)
{
    const unsigned __int128 mult = ((unsigned __int128)2549297995355413924ULL << 64) | 4865540595714422341ULL;
    g->state = g->state * mult + g->inc;
    const uint64_t x = (uint64_t)(g->state >> 64) ^ (uint64_t)g->state;
    const unsigned rot = (unsigned)(g->state >> 122);
    return (x >> rot) | (x << ((64u - rot) & 63u));
}

static inline double pcg64_double(pse_normals *g)
{
    return (double)(pcg64_next(g) >> 11) * (1.0 / 9007199254740992.0);
}

/* One standard normal, as numpy's random_standard_normal draws it: a word gives the layer (8 bits),
 * the sign (1) and the magnitude (52); inside the layer's rectangle (99.3 %) it is returned at once,
 * else the wedge's test or the tail's draws decide, with more words. */
static double pse_normal(pse_normals *g)
{
    for (;;) {
        uint64_t w = pcg64_next(g);
        const int idx = (int)(w & 0xff);
        w >>= 8;
        const int sign = (int)(w & 1);
        const uint64_t rabs = (w >> 1) & 0x000fffffffffffffULL;
        double x = (double)(int64_t)rabs * g->wi[idx];           /* rabs < 2^52: exact */
        if (sign)
            x = -x;
        if (rabs < g->ki[idx])
            return x;
        if (idx == 0) {
            for (;;) {
                const double xx = -g->inv_r * g->log1p(-pcg64_double(g));
                const double yy = -g->log1p(-pcg64_double(g));
                if (yy + yy > xx * xx)
                    return ((rabs >> 8) & 1) ? -(g->r + xx) : g->r + xx;
            }
        }
        if ((g->fi[idx - 1] - g->fi[idx]) * pcg64_double(g) + g->fi[idx] < g->exp(-0.5 * x * x))
            return x;
    }
}

static void pse_normals_open(pse_normals *g, const uint64_t *words, const uint64_t *ki, const double *real,
                             void *exp_fn, void *log1p_fn)
{
    g->state = ((unsigned __int128)words[1] << 64) | words[0];
    g->inc = ((unsigned __int128)words[3] << 64) | words[2];
    g->ki = ki;
    g->wi = real;
    g->fi = real + 256;
    g->r = real[512];
    g->inv_r = real[513];
    g->exp = (pse_math_fn)exp_fn;
    g->log1p = (pse_math_fn)log1p_fn;
}

static void pse_normals_close(const pse_normals *g, uint64_t *words)
{
    words[0] = (uint64_t)g->state;
    words[1] = (uint64_t)(g->state >> 64);
}

/* n standard normals into out, from the PCG64 state words (state low, high, increment low, high;
 * the state is updated): numpy's Generator.standard_normal(n) of that state. ki, real (wi, fi, r,
 * 1/r), exp and log1p: numpy's tables and the C library's functions (core/ziggurat.py). */
EXPORT void pse_normal_fill(int64_t n, double *out, uint64_t *words, const uint64_t *ki, const double *real,
                            void *exp_fn, void *log1p_fn)
{
    pse_normals g;
    pse_normals_open(&g, words, ki, real, exp_fn, log1p_fn);
    for (int64_t i = 0; i < n; i++)
        out[i] = pse_normal(&g);
    pse_normals_close(&g, words);
}

/* A block of the truncated Gaussian, drawn whole: the n g points of Z (n x g x 3) take three
 * standard normals each, in order; each point with |Z|^2 > limit is drawn again, in rounds (every
 * point still outside, in order, three fresh normals), and every point is scaled by sigma3 (3 g) as
 * it is written. The same numbers as numpy's path: Z = standard_normal((n, g, 3)), then
 * rng.standard_normal((m, 3)) for the m points outside each round. idx: room for n g indices.
 * Returns how many redraws there were. */
EXPORT int64_t pse_reject_draw(int64_t n, int64_t g, double *Z, const double *sigma3, double limit,
                               uint64_t *words, const uint64_t *ki, const double *real, void *exp_fn,
                               void *log1p_fn, int64_t *idx)
{
    pse_normals gen;
    pse_normals_open(&gen, words, ki, real, exp_fn, log1p_fn);
    int64_t count = 0, redraws = 0;
    for (int64_t q = 0; q < n; q++) {
        double *row = Z + q * g * 3;
        for (int64_t j = 0; j < g; j++) {
            const double x = pse_normal(&gen), y = pse_normal(&gen), z = pse_normal(&gen);
            row[3 * j] = x * sigma3[3 * j];
            row[3 * j + 1] = y * sigma3[3 * j + 1];
            row[3 * j + 2] = z * sigma3[3 * j + 2];
            idx[count] = q * g + j;
            count += (x * x + y * y) + z * z > limit;
        }
    }
    while (count) {
        redraws += count;
        int64_t kept = 0;
        for (int64_t i = 0; i < count; i++) {
            const int64_t p = idx[i], j = p % g;
            const double x = pse_normal(&gen), y = pse_normal(&gen), z = pse_normal(&gen);
            Z[3 * p] = x * sigma3[3 * j];
            Z[3 * p + 1] = y * sigma3[3 * j + 1];
            Z[3 * p + 2] = z * sigma3[3 * j + 2];
            idx[kept] = p;
            kept += (x * x + y * y) + z * z > limit;
        }
        count = kept;
    }
    pse_normals_close(&gen, words);
    return redraws;
}
