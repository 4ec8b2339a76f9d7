/* The truncated Gaussian's rejection pass (core/sampling.py, Sampler.block): in one pass over a
 * block of standard normals, find the points whose 3-vector leaves the ball |Z_J|^2 > limit and
 * scale every point by its sigma_J (numpy needs three passes: the squared norms, their indices and
 * the product). The norm is summed (x x + y y) + z z, as mesh.squared_norms sums it, and each
 * product is one rounding, so the flagged points and the scaled values are numpy's bit for bit.
 */
#include <stdint.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* Version of the calling convention below. */
EXPORT int64_t pse_reject_version(void) { return 1; }

/* Z: n points of g control points (n x g x 3, row-major float64), scaled in place by sigma (g).
 * out: the flat indices q g + j of the points with |Z_qj|^2 > limit (before scaling), in
 * increasing order; room for n g. Returns how many there are. */
EXPORT int64_t pse_reject_scale(int64_t n, int64_t g, double *Z, const double *sigma, double limit,
                                int64_t *out)
{
    int64_t count = 0;
    for (int64_t q = 0; q < n; q++) {
        double *row = Z + q * g * 3;
        for (int64_t j = 0; j < g; j++) {
            double *p = row + j * 3;
            const double x = p[0], y = p[1], z = p[2], s = sigma[j];
            const double r2 = (x * x + y * y) + z * z;
            out[count] = q * g + j;
            count += r2 > limit;               /* branch-free: the index is kept only when it counts */
            p[0] = x * s;
            p[1] = y * s;
            p[2] = z * s;
        }
    }
    return count;
}
