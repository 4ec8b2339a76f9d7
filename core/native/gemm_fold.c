/* The Monte Carlo's deviation tiles computed and folded in registers (core/tile_kernel.py).
 *
 * A tile D = X A (q samples x 3g, times 3g x n vertices) was a GEMM into memory followed by a
 * pass over it (fold.c). Here each small block of D (R samples x SW vertices) is summed in
 * registers, over the 3g products in order, and folded at once: per-vertex max and min, per-sample
 * largest d * wpos and d * wneg, and the exceedance counts (screened by the block's largest term,
 * so only blocks where some sample leaves its zone are counted element by element). The tile
 * never reaches memory, and the fold's work overlaps the products'.
 *
 * Every element is the same sequence of operations wherever it sits in a tile (a multiply-add
 * over k = 0 .. 3g - 1 in order, from zero), so results do not depend on the tile sizes, the
 * chunks of samples or the workers. The multiply-add is fused with AVX2, AVX-512 and NEON (so
 * the AVX2 and AVX-512 builds give the same bits), a product and a sum with SSE. They are not
 * numpy's bits: numpy's GEMM sums in its own order (both within float32 rounding of the exact
 * product).
 *
 * No C library, no Python API (see fold.c); the caller gives the work space.
 */
#include "simd.h"

/* Samples per register block: as many as the accumulators leave registers for (C vectors each). */
#if defined(__AVX512F__)
#define R 12
#elif defined(__AVX2__) && defined(__FMA__)
#define R 6
#elif defined(__ARM_NEON)
#define R 8
#else
#define R 4
#endif
#define C 2               /* vectors across: a strip of SW vertices */
#define SW (C * VW)

/* Version of the calling convention below; the loader refuses a library of another version. */
EXPORT int64_t pse_gemm_fold_version(void) { return 1; }

/* Floats of work space pse_gemm_fold needs for q samples and k = 3g coordinates. */
EXPORT int64_t pse_gemm_fold_work(int64_t q, int64_t k)
{
    return 16 + k * SW + R * SW + 2 * (q + R) * VW + ((q + R - 1) / R) * R * k;
}

/* The products of one panel of R samples (x: k-major) with one strip (P: k x SW) into tile
 * (R x SW): the accumulators stay in registers through the k products and are stored once. */
static inline __attribute__((always_inline)) void micro(const float *x, const float *P, int64_t k, float *tile)
{
    vf acc[R][C];
    for (int r = 0; r < R; r++)
        for (int c = 0; c < C; c++) acc[r][c] = VSET(0.0f);
    for (int64_t t = 0; t < k; t++) {
        vf a[C];
        for (int c = 0; c < C; c++) a[c] = VLOADA(P + t * SW + c * VW);
        for (int r = 0; r < R; r++) {
            const vf b = VSET(x[t * R + r]);
            for (int c = 0; c < C; c++) acc[r][c] = VFMA(b, a[c], acc[r][c]);
        }
    }
    for (int r = 0; r < R; r++)
        for (int c = 0; c < C; c++) VSTORE(tile + r * SW + c * VW, acc[r][c]);
}

/* One strip of SW vertices (packed P: k x SW, zero past the block's end) for every sample. */
static inline __attribute__((always_inline)) void strip(const float *Xp, int64_t q, int64_t k, const float *P,
    int64_t width, float *vmax, float *vmin, const float *wpos, const float *wneg, float *rp, float *rn,
    int64_t *exceed, float *tile, const int unit)
{
    vf wp[C], wn[C];
    for (int c = 0; c < C; c++) {
        wp[c] = width == SW ? VLOAD(wpos + c * VW) : VSET(0.0f);
        wn[c] = width == SW ? VLOAD(wneg + c * VW) : VSET(0.0f);
    }
    for (int64_t i = 0; i < q; i += R) {
        const int64_t rows = q - i < R ? q - i : R;
        micro(Xp + i * k, P, k, tile);
        if (width < SW) {                    /* the block's last, partial strip: element by element */
            for (int64_t r = 0; r < rows; r++) {
                float p = -BIG, m = -BIG;
                for (int64_t j = 0; j < width; j++) {
                    const float d = tile[r * SW + j];
                    vmax[j] = mx(vmax[j], d); vmin[j] = mn(vmin[j], d);
                    const float dp = d * wpos[j], dn = d * wneg[j];
                    p = mx(p, dp); m = mx(m, dn);
                    exceed[j] += (dp > 1.0f) | (dn > 1.0f);
                }
                rp[(i + r) * VW] = mx(rp[(i + r) * VW], p);
                rn[(i + r) * VW] = unit ? mn(rn[(i + r) * VW], -m) : mx(rn[(i + r) * VW], m);
            }
            continue;
        }
        vf screen = VSET(-BIG);
        for (int c = 0; c < C; c++) {
            vf hi = VLOADA(tile + c * VW), lo = hi;
            for (int r = 1; r < R; r++) {
                const vf d = VLOADA(tile + r * SW + c * VW);
                hi = VMAX(hi, d); lo = VMIN(lo, d);
            }
            VSTORE(vmax + c * VW, VMAX(VLOAD(vmax + c * VW), hi));
            VSTORE(vmin + c * VW, VMIN(VLOAD(vmin + c * VW), lo));
            if (unit) screen = VMAX(screen, VMAX(hi, VMUL(lo, VSET(-1.0f))));
        }
        /* Rows past q repeat the last sample: max and min do not change, and they are not counted. */
        for (int r = 0; r < R; r++) {
            float *prow = rp + (i + r) * VW, *nrow = rn + (i + r) * VW;
            const float *row = tile + r * SW;
            if (unit) {
                vf hi = VLOADA(row), lo = hi;
                for (int c = 1; c < C; c++) { const vf d = VLOADA(row + c * VW); hi = VMAX(hi, d); lo = VMIN(lo, d); }
                VSTORE(prow, VMAX(VLOAD(prow), hi));
                VSTORE(nrow, VMIN(VLOAD(nrow), lo));
            } else {
                vf p = VMUL(VLOADA(row), wp[0]), m = VMUL(VLOADA(row), wn[0]);
                for (int c = 1; c < C; c++) {
                    const vf d = VLOADA(row + c * VW);
                    p = VMAX(p, VMUL(d, wp[c])); m = VMAX(m, VMUL(d, wn[c]));
                }
                VSTORE(prow, VMAX(VLOAD(prow), p));
                VSTORE(nrow, VMAX(VLOAD(nrow), m));
                screen = VMAX(screen, VMAX(p, m));
            }
        }
        if (VANY_GT1(screen))                /* some sample leaves its zone here: count exactly */
            for (int64_t r = 0; r < rows; r++)
                for (int j = 0; j < SW; j++) {
                    const float d = tile[r * SW + j];
                    exceed[j] += (d * wpos[j] > 1.0f) | (d * wneg[j] > 1.0f);
                }
    }
}

__attribute__((no_builtin)) static void run(const float *X, int64_t q, int64_t k, const float *A, int64_t n, int64_t lda,
    float *vmax, float *vmin, const float *wpos, const float *wneg, float *pos, float *neg,
    int64_t *exceed, float *work, const int unit)
{
    float *P = (float *)(((uintptr_t)work + 63) & ~(uintptr_t)63);  /* aligned for whole-vector loads */
    float *tile = P + k * SW, *rp = tile + R * SW, *rn = rp + (q + R) * VW, *Xp = rn + (q + R) * VW;
    for (int64_t i = 0; i < (q + R) * VW; i++) { rp[i] = -BIG; rn[i] = unit ? BIG : -BIG; }
    /* The samples in panels of R, k-major (rows past q repeat the last sample): the products then
     * broadcast from one stream. */
    const int64_t panels = (q + R - 1) / R;
    for (int64_t b = 0; b < panels; b++)
        for (int r = 0; r < R; r++) {
            const int64_t row = b * R + r < q ? b * R + r : q - 1;
            for (int64_t t = 0; t < k; t++) Xp[(b * k + t) * R + r] = X[row * k + t];
        }
    for (int64_t j0 = 0; j0 < n; j0 += SW) {
        const int64_t width = n - j0 < SW ? n - j0 : SW;
        for (int64_t t = 0; t < k; t++)
            for (int j = 0; j < SW; j++) P[t * SW + j] = j < width ? A[t * lda + j0 + j] : 0.0f;
        strip(Xp, q, k, P, width, vmax + j0, vmin + j0, wpos + j0, wneg + j0, rp, rn, exceed + j0, tile, unit);
    }
    for (int64_t i = 0; i < q; i++) {
        float p = rp[i * VW], m = rn[i * VW];
        for (int l = 1; l < VW; l++) { p = mx(p, rp[i * VW + l]); m = unit ? mn(m, rn[i * VW + l]) : mx(m, rn[i * VW + l]); }
        pos[i] = mx(pos[i], p);
        neg[i] = mx(neg[i], unit ? -m : m);
    }
}

/* Deviations D = X A of samples X (q x k, row-major) on a block of n vertices A (k x n, row
 * stride lda floats), folded into the running reductions as pse_fold_tile folds a tile:
 *
 * vmax, vmin (n)   per-vertex max / min of d, updated
 * wpos, wneg (n)   weights of rho's terms d * wpos, d * wneg (1 and -ratio where required, else 0)
 * pos, neg (q)     per-sample max of d * wpos and d * wneg, updated
 * exceed (n)       per-vertex count of samples with d * wpos > 1 or d * wneg > 1, updated
 * unit             nonzero when every wpos is 1 and every wneg -1: max(-d) is taken as -min(d)
 * work             pse_gemm_fold_work(q, k) floats
 */
EXPORT void pse_gemm_fold(const float *X, int64_t q, int64_t k, const float *A, int64_t n, int64_t lda,
    float *vmax, float *vmin, const float *wpos, const float *wneg, float *pos, float *neg,
    int64_t *exceed, int64_t unit, float *work)
{
    if (q <= 0 || n <= 0) return;
    if (unit) run(X, q, k, A, n, lda, vmax, vmin, wpos, wneg, pos, neg, exceed, work, 1);
    else run(X, q, k, A, n, lda, vmax, vmin, wpos, wneg, pos, neg, exceed, work, 0);
}
