"""Envelope: building W (Bezier) and one variant.

Floors measured in the same run, best of three, interleaved:
(a) ``np.einsum('ni,nj,nk->nijk')`` of the three 1-D Bernstein bases in closed form
    (``C(p, i) u^i (1 - u)^(p - i)``), the local coordinates given — the bare tensor product;
(b) PyGeM's FFD algorithm, as its ``FFD.__call__`` does it (transcribed here: Bernstein rows by
    ``np.power`` and ``binom``, then one pass per control point accumulating the shift of the
    points), on the same points — it deforms the points by one set of moves rather than building W;
(c) for a variant, the bare product ``W @ dP``.
Cases: 100,000 and 1,000,000 points, g = 24 (4x3x2), 64 (4x4x4), 512 (8x8x8).
Targets: W within 1.2x of (a) and faster than (b); a variant within 1.2x of (c).
"""

import time

import numpy as np
from _common import best_times, write
from scipy import special

from core.envelope.volume import Envelope

CASES = [(100_000, (4, 3, 2)), (100_000, (4, 4, 4)), (100_000, (8, 8, 8)),
         (1_000_000, (4, 3, 2)), (1_000_000, (4, 4, 4)), (1_000_000, (8, 8, 8))]


def bernstein_closed(x, count):
    p = count - 1
    return np.stack([special.binom(p, i) * x**i * (1 - x) ** (p - i) for i in range(count)], axis=1)


def einsum_floor(uvw, counts):
    b = [bernstein_closed(uvw[:, a], counts[a]) for a in range(3)]
    return np.einsum("ni,nj,nk->nijk", *b).reshape(len(uvw), -1)


def pygem_ffd(uvw, mu):
    """PyGeM's T mapping: the shift of points in the unit cube for control moves mu (l, m, n, 3)."""
    (L, M, Nn), pts = mu.shape[:3], uvw
    bx, by, bz = (np.array([special.binom(c - 1, i) * np.power(1 - pts[:, a], c - 1 - i) * np.power(pts[:, a], i)
                            for i in range(c)]) for a, c in enumerate((L, M, Nn)))
    sx = sy = sz = 0.0
    for j in range(M):
        for k in range(Nn):
            byz = by[j] * bz[k]
            for i in range(L):
                aux = bx[i] * byz
                sx = sx + aux * mu[i, j, k, 0]
                sy = sy + aux * mu[i, j, k, 1]
                sz = sz + aux * mu[i, j, k, 2]
    return np.stack([sx, sy, sz], axis=1) + pts


def measure(n, counts, rng):
    pts = rng.random((n, 3)) * [150.0, 90.0, 25.0]
    env = Envelope.around(pts, counts=counts, padding=0.02)
    uvw = env.local_coords(pts)
    mu = rng.normal(size=counts + (3,)) * 0.01
    few = slice(0, 50_000)                    # checked on a part of the points (W at 1M, g = 512 is 4 GB)
    W = env.weights(pts[few])
    np.testing.assert_allclose(W, einsum_floor(uvw[few], counts), rtol=0, atol=1e-13)
    np.testing.assert_allclose(pygem_ffd(uvw[few], mu) - uvw[few], W @ mu.reshape(-1, 3), rtol=0, atol=1e-12)
    del W
    t_w = t_e = t_p = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        env.weights(pts)
        t_w = min(t_w, time.perf_counter() - t0)
        t0 = time.perf_counter()
        einsum_floor(uvw, counts)
        t_e = min(t_e, time.perf_counter() - t0)
        t0 = time.perf_counter()
        pygem_ffd(uvw, mu)
        t_p = min(t_p, time.perf_counter() - t0)
    return {"points": n, "counts": list(counts), "g": int(np.prod(counts)), "build_W_s": t_w,
            "einsum_floor_s": t_e, "pygem_ffd_s": t_p, "build_over_einsum": t_w / t_e,
            "build_over_pygem": t_w / t_p, "target_build_over_einsum": 1.2, "target_build_over_pygem": 1.0}


def main():
    rng = np.random.default_rng(0)
    runs = []
    for n, counts in CASES:
        runs.append(measure(n, counts, rng))
        print(runs[-1], flush=True)
    pts = rng.random((100_000, 3)) * [150.0, 90.0, 25.0]
    env = Envelope.around(pts, counts=(4, 4, 4), padding=0.02)
    W = env.weights(pts)
    dP = rng.normal(size=(env.g, 3))
    t = best_times({"bare": lambda: W @ dP, "variant": lambda: env.deform(pts, dP, weights=W)}, rounds=15, number=5)
    t_bare, t_variant = t["bare"], t["variant"]
    write("envelope", {"runs": runs, "variant": {"points": 100_000, "g": 64, "bare_product_s": t_bare,
                                                 "variant_s": t_variant, "variant_over_bare": t_variant / t_bare,
                                                 "target_variant_over_bare": 1.2}})


if __name__ == "__main__":
    main()
