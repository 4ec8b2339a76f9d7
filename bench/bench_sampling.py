"""Sampling cost (issue 17, item 1): exact truncated-Gaussian displacements (rejection, the default
without correlation) and the copula path (quantiles of the chi distribution, used with spatial
correlation), against a plain standard-normal draw of the same shape (the floor, same run, interleaved,
best of 21).
Q = 10,000, g = 64. Target: truncated sampling within 1.3x of the plain draw.
"""

import numpy as np

from _common import best_time, best_times, write


def main():
    from core.sampling import Sampler, correlation_matrix

    g, Q = 64, 10_000
    radii = np.linspace(0.5, 3.0, g)
    rng = np.random.default_rng(0)

    def plain():
        rng.standard_normal((Q, g, 3))

    def truncated():
        Sampler(radii, eta=3.0, truncate=True, seed=1).draw(Q)

    def truncated_chunks():                     # as the Monte Carlo draws: chunks of 1024
        s = Sampler(radii, eta=3.0, truncate=True, seed=1)
        for _ in range(Q // 1024 + 1):
            s.draw(1024)

    P = np.column_stack([np.arange(g) * 10.0, np.zeros(g), np.zeros(g)])
    C = correlation_matrix(P, 1e-3)             # practically independent: the quantile path's cost alone
    quantile = Sampler(radii, eta=3.0, truncate=True, seed=1, correlation=C)

    def quantiles():
        Sampler(radii, eta=3.0, truncate=True, seed=1, correlation=C).draw(Q)

    assert not quantile._reject
    t = best_times({"plain": plain, "truncated": truncated, "chunks": truncated_chunks}, rounds=21)
    floor, t_rej = t["plain"], t["truncated"]
    t_chunks = t["chunks"] * Q / (1024 * (Q // 1024 + 1))
    t_q = best_time(quantiles, repeat=5)
    write("sampling", {"g": g, "Q": Q, "floor_standard_normal_s": floor, "truncated_rejection_s": t_rej,
                       "rejection_over_floor": t_rej / floor, "rejection_in_chunks_over_floor": t_chunks / floor,
                       "truncated_quantiles_s": t_q,
                       "quantiles_over_floor": t_q / floor, "target_over_floor": 1.3})


if __name__ == "__main__":
    main()
