/* The dense Bezier weights W (core/basis.py, _bezier_weights): the tensor product of three 1-D
 * Bernstein bases, written in one sequential pass (numpy needs a product buffer per block and a
 * transposed copy into W). Each weight is bu * (bv * bw), numpy's order: the same bits.
 */
#include <stdint.h>

#if defined(_WIN32)
#define EXPORT __declspec(dllexport)
#else
#define EXPORT __attribute__((visibility("default")))
#endif

/* Version of the calling convention below. */
EXPORT int64_t pse_tensor_version(void) { return 1; }

/* Rows [lo, hi) of W (n x l m k, row-major) from the 1-D bases bu (n x l), bv (n x m), bw (n x k),
 * all row-major float64: W[p, (i m + j) k + c] = bu[p, i] * (bv[p, j] * bw[p, c]).
 * vw: work, m k floats. Two threads fill disjoint row ranges. */
EXPORT void pse_tensor3(int64_t lo, int64_t hi, int64_t l, int64_t m, int64_t k, const double *bu,
                        const double *bv, const double *bw, double *W, double *vw)
{
    const int64_t g = l * m * k, mk = m * k;
    for (int64_t p = lo; p < hi; p++) {
        const double *u = bu + p * l, *v = bv + p * m, *w = bw + p * k;
        for (int64_t j = 0; j < m; j++)
            for (int64_t c = 0; c < k; c++) vw[j * k + c] = v[j] * w[c];
        double *row = W + p * g;
        for (int64_t i = 0; i < l; i++) {
            const double a = u[i];
            for (int64_t q = 0; q < mk; q++) row[i * mk + q] = a * vw[q];
        }
    }
}
