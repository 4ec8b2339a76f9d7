"""Envelope: building W and one variant for 100,000 points, 4x4x4 Bezier.

Floors measured in the same run:
(a) the bare product W @ dP on the same shapes,
(b) a straightforward per-control-point evaluation of the Bernstein sum in the
    style of PyGeM's FFD (one tensor-product weight vector per control point).
Targets (issue 2): building W costs at most one evaluation of (b); a variant
costs at most 1.2x the bare product.
"""

from math import comb

import numpy as np

from _common import best_time, write
from core.envelope import Envelope

N = 100_000
COUNTS = (4, 4, 4)


def pygem_style(uvw, dP_grid):
    """Per-control-point Bernstein sum: x' - x = sum_ijk B_i(u) B_j(v) B_k(w) dP_ijk."""
    l, m, n = (c - 1 for c in dP_grid.shape[:3])
    u, v, w = uvw.T
    shift = np.zeros((len(uvw), 3))
    for i in range(l + 1):
        bu = comb(l, i) * u**i * (1 - u) ** (l - i)
        for j in range(m + 1):
            bv = comb(m, j) * v**j * (1 - v) ** (m - j)
            for k in range(n + 1):
                bw = comb(n, k) * w**k * (1 - w) ** (n - k)
                shift += (bu * bv * bw)[:, None] * dP_grid[i, j, k]
    return shift


def main():
    rng = np.random.default_rng(0)
    pts = rng.random((N, 3)) * [150.0, 90.0, 25.0]
    env = Envelope.around(pts, counts=COUNTS, padding=0.02)
    dP = rng.normal(size=(env.g, 3))
    uvw = env.local_coords(pts)
    W = env.weights(pts)

    np.testing.assert_allclose(pts + pygem_style(uvw, dP.reshape(COUNTS + (3,))),
                               env.deform(pts, dP, weights=W), atol=1e-9)

    t_build = best_time(lambda: env.weights(pts), repeat=5)
    t_pygem = best_time(lambda: pygem_style(uvw, dP.reshape(COUNTS + (3,))), repeat=3)
    t_bare = best_time(lambda: W @ dP, repeat=15, number=5)
    t_variant = best_time(lambda: env.deform(pts, dP, weights=W), repeat=15, number=5)
    write("envelope", {
        "points": N, "counts": COUNTS,
        "build_W_s": t_build, "pygem_style_eval_s": t_pygem,
        "build_over_pygem": t_build / t_pygem, "target_build_over_pygem": 1.0,
        "bare_product_s": t_bare, "variant_s": t_variant,
        "variant_over_bare": t_variant / t_bare, "target_variant_over_bare": 1.2,
    })


if __name__ == "__main__":
    main()
