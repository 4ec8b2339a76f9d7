"""Sampling cost (issue 17, item 1): exact truncated-Gaussian displacements (rejection, the default
without correlation) and the copula path (quantiles of the chi distribution, used with spatial
correlation), against a plain standard-normal draw of the same shape (the floor: numpy's
``standard_normal``, same run, interleaved, best of 21).
Q = 10,000, g = 64. Target: truncated sampling within 1.3x of the plain draw.

Also timed beside them: the compiled kernel's own plain draw of the same numbers (``pse_normal_fill``:
what the truncation costs over its generator) and the path before the compiled draw (numpy's draw,
then the compiled passes), which the sampler still takes where numpy's tables cannot be confirmed.
"""

from unittest import mock

import numpy as np

from _common import best_time, best_times, write


def main():
    from core import native
    from core.sampling import ziggurat
    from core.sampling.sampler import Sampler, correlation_matrix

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

    tables, lib = ziggurat.tables(), native.reject_kernel()
    words = ziggurat.pcg64_words(np.random.PCG64(3))

    def kernel_plain():                         # the compiled generator alone, into a fresh array
        out = np.empty((Q, g, 3))
        lib.pse_normal_fill(out.size, out.ctypes.data, words.copy().ctypes.data, *tables.args())

    def passes():                               # numpy's draw, then the compiled passes over it
        with mock.patch.object(ziggurat, "tables", lambda: None):
            Sampler(radii, eta=3.0, truncate=True, seed=1).draw(Q)

    assert not quantile._reject
    cases = {"plain": plain, "truncated": truncated, "chunks": truncated_chunks}
    if tables is not None:
        cases |= {"kernel_plain": kernel_plain, "passes": passes}
    t = best_times(cases, rounds=21)
    floor, t_rej = t["plain"], t["truncated"]
    t_chunks = t["chunks"] * Q / (1024 * (Q // 1024 + 1))
    t_q = best_time(quantiles, repeat=5)
    write("sampling", {"g": g, "Q": Q, "floor_standard_normal_s": floor, "truncated_rejection_s": t_rej,
                       "rejection_over_floor": t_rej / floor, "rejection_in_chunks_over_floor": t_chunks / floor,
                       "truncated_quantiles_s": t_q,
                       "quantiles_over_floor": t_q / floor, "target_over_floor": 1.3,
                       "compiled_draw": tables is not None, "sampler_path": native.describe(),
                       **({"kernel_plain_s": t["kernel_plain"], "kernel_plain_over_floor": t["kernel_plain"] / floor,
                           "rejection_over_kernel_plain": t_rej / t["kernel_plain"],
                           "numpy_draw_and_passes_over_floor": t["passes"] / floor} if tables is not None else {})})


if __name__ == "__main__":
    main()
