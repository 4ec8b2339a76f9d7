/* The truncated Gaussian's rejection passes (core/sampling/sampler.py, Sampler._truncated) over a
 * block numpy drew: in one pass over a block of standard normals, find the points whose 3-vector
 * leaves the ball |Z_J|^2 > limit and scale every point by its sigma_J (numpy needs three passes:
 * the squared norms, their indices and the product); then, for each round of fresh draws, put them
 * in place of the points still outside, scaled, and keep those that are outside again (numpy needs
 * five small passes a round). The norm is summed (x x + y y) + z z, as mesh.squared_norms sums it,
 * and each product is one rounding, so the flagged points and the scaled values are numpy's bit
 * for bit.
 */
#include <stdint.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* Version of the calling convention below. */
EXPORT int64_t pse_reject_version(void) { return 4; }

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
