/* One fused pass over a deviation tile: the Monte Carlo's exact reductions (core/tile_kernel.py).
 *
 * numpy needs four passes over a tile (max and min down the samples, max and min across the
 * vertices), each a full read of the tile. This reads it once, with
 * explicit SIMD (AVX-512, AVX2, SSE or NEON, whichever the build targets). Every result is a max, a
 * min or an integer count, so it is bit-identical to the numpy path for finite input, whatever the
 * order of operations.
 *
 * No C library, no Python API: loaded with ctypes (core/native/__init__.py), built for each platform
 * of the extension by tools/build_native.py. Compiled without fast-math: the products d * w round
 * in IEEE single precision, as numpy's do.
 */
#include "simd.h"

#if defined(_WIN32)
/* linked without a C runtime: the DLL's entry point (for the whole library) does nothing */
int __stdcall DllMainCRTStartup(void *module, unsigned long reason, void *reserved)
{
    (void)module; (void)reason; (void)reserved;
    return 1;
}
#endif

#define ROWS 4 /* samples per step: vmax, vmin and the weights are loaded once for four rows */
static inline float hmax(vf v) { float t[VW]; VSTORE(t, v); float m = t[0]; for (int l = 1; l < VW; l++) m = mx(m, t[l]); return m; }
static inline float hmin(vf v) { float t[VW]; VSTORE(t, v); float m = t[0]; for (int l = 1; l < VW; l++) m = mn(m, t[l]); return m; }

/* Version of the calling convention below; the loader refuses a library of another version. */
EXPORT int64_t pse_fold_version(void) { return 2; }

/* The fold of D (q samples x n vertices, row stride ld floats); see pse_fold_tile. */
static inline __attribute__((always_inline)) void body(const float *D, int64_t q, int64_t n, int64_t ld,
    float *vmax, float *vmin, const float *wpos, const float *wneg, float *pos, float *neg, int64_t *exceed, const int unit)
{
    const int64_t nv = n - n % VW;
    for (int64_t i = 0; i < q; i += ROWS) {
        const int64_t r = q - i < ROWS ? q - i : ROWS;
        const float *row[ROWS];
        for (int k = 0; k < ROWS; k++) row[k] = D + (i + (k < r ? k : r - 1)) * ld;
        vf p0 = VSET(-BIG), p1 = p0, p2 = p0, p3 = p0;
        vf m0 = unit ? VSET(BIG) : VSET(-BIG), m1 = m0, m2 = m0, m3 = m0;
        for (int64_t j = 0; j < nv; j += VW) {
            const vf d0 = VLOAD(row[0] + j), d1 = VLOAD(row[1] + j), d2 = VLOAD(row[2] + j), d3 = VLOAD(row[3] + j);
            VSTORE(vmax + j, VMAX(VLOAD(vmax + j), VMAX(VMAX(d0, d1), VMAX(d2, d3))));
            VSTORE(vmin + j, VMIN(VLOAD(vmin + j), VMIN(VMIN(d0, d1), VMIN(d2, d3))));
            if (unit) {
                p0 = VMAX(p0, d0); p1 = VMAX(p1, d1); p2 = VMAX(p2, d2); p3 = VMAX(p3, d3);
                m0 = VMIN(m0, d0); m1 = VMIN(m1, d1); m2 = VMIN(m2, d2); m3 = VMIN(m3, d3);
            } else {
                const vf wp = VLOAD(wpos + j), wn = VLOAD(wneg + j);
                p0 = VMAX(p0, VMUL(d0, wp)); p1 = VMAX(p1, VMUL(d1, wp)); p2 = VMAX(p2, VMUL(d2, wp)); p3 = VMAX(p3, VMUL(d3, wp));
                m0 = VMAX(m0, VMUL(d0, wn)); m1 = VMAX(m1, VMUL(d1, wn)); m2 = VMAX(m2, VMUL(d2, wn)); m3 = VMAX(m3, VMUL(d3, wn));
            }
        }
        float rp[ROWS] = {hmax(p0), hmax(p1), hmax(p2), hmax(p3)};
        float rn[ROWS];
        if (unit) { rn[0] = -hmin(m0); rn[1] = -hmin(m1); rn[2] = -hmin(m2); rn[3] = -hmin(m3); }
        else { rn[0] = hmax(m0); rn[1] = hmax(m1); rn[2] = hmax(m2); rn[3] = hmax(m3); }
        for (int64_t j = nv; j < n; j++) {
            float hi = -BIG, lo = BIG;
            for (int k = 0; k < ROWS; k++) {
                const float d = row[k][j];
                hi = mx(hi, d); lo = mn(lo, d);
                rp[k] = mx(rp[k], d * wpos[j]); rn[k] = mx(rn[k], d * wneg[j]);
            }
            vmax[j] = mx(vmax[j], hi); vmin[j] = mn(vmin[j], lo);
        }
        for (int64_t k = 0; k < r; k++) {
            pos[i + k] = mx(pos[i + k], rp[k]);
            neg[i + k] = mx(neg[i + k], rn[k]);
            if (rp[k] > 1.0f || rn[k] > 1.0f) {
                const float *d = row[k];
                for (int64_t c = 0; c < n; c++)
                    exceed[c] += (d[c] * wpos[c] > 1.0f) | (d[c] * wneg[c] > 1.0f);
            }
        }
    }
}
/* Fold tile D (q samples x n vertices, row stride ld floats) into the running reductions.
 *
 * vmax, vmin (n)   per-vertex max / min of d over the samples, updated
 * wpos, wneg (n)   weights: rho's terms are d * wpos and d * wneg (1 and -ratio where the vertex
 *                  is required, 0 where not; the caller skips blocks without required vertices)
 * pos, neg (q)     per-sample max of d * wpos and of d * wneg, updated
 * exceed (n)       per-vertex count of samples with d * wpos > 1 or d * wneg > 1, updated; only
 *                  the rows whose maximum exceeds 1 are read a second time
 * unit             nonzero when every wpos is 1 and every wneg -1 (a symmetric, all-required
 *                  block): max(d * -1) is then taken as -min(d), the same bits, fewer operations
 */
EXPORT void pse_fold_tile(const float *D, int64_t q, int64_t n, int64_t ld, float *vmax, float *vmin,
    const float *wpos, const float *wneg, float *pos, float *neg, int64_t *exceed, int64_t unit)
{
    if (unit) body(D, q, n, ld, vmax, vmin, wpos, wneg, pos, neg, exceed, 1);
    else body(D, q, n, ld, vmax, vmin, wpos, wneg, pos, neg, exceed, 0);
}
