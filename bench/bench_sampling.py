"""Sampling cost: exact truncated-Gaussian displacements (numpy's draw, then the compiled rejection
passes: the default without correlation), the same with numpy alone (``PSE_NATIVE=0``), and the
copula path (quantiles of the chi distribution, used with spatial correlation), against a plain
standard-normal draw of the same shape (the floor: numpy's ``standard_normal``, same run,
interleaved, best of 21). Q = 10,000, g = 64. Target: truncated sampling within 1.3x of the plain draw.

Also recorded: the sampling's share of the Monte Carlo phase of the demo study (the phase it runs
in), which is why no compiled normal draw is kept: it would save a part of that share only.
"""

import os
from unittest import mock

import numpy as np
from _common import best_time, best_times, write


def main():
    import core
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

    def numpy_only():
        with mock.patch.dict(os.environ, {"PSE_NATIVE": "0"}):
            Sampler(radii, eta=3.0, truncate=True, seed=1).draw(Q)

    P = np.column_stack([np.arange(g) * 10.0, np.zeros(g), np.zeros(g)])
    C = correlation_matrix(P, 1e-3)             # practically independent: the quantile path's cost alone
    quantile = Sampler(radii, eta=3.0, truncate=True, seed=1, correlation=C)

    def quantiles():
        Sampler(radii, eta=3.0, truncate=True, seed=1, correlation=C).draw(Q)

    assert not quantile._reject
    t = best_times({"plain": plain, "truncated": truncated, "chunks": truncated_chunks, "numpy": numpy_only},
                   rounds=21)
    floor, t_rej = t["plain"], t["truncated"]
    t_chunks = t["chunks"] * Q / (1024 * (Q // 1024 + 1))
    t_q = best_time(quantiles, repeat=5)
    # The share of the demo study's Monte Carlo phase that drawing its samples takes.
    cfg = core.StudyConfig.from_toml(os.path.join(os.path.dirname(__file__), "..", "presets",
                                                  "hinge_plate_six_sigma.toml"))
    part = core.hinge_plate()
    study = core.run_study(cfg, part.vertices, part.faces)
    demo_draw = best_time(lambda: Sampler(study.radii, eta=cfg.zones.eta, truncate=True,
                                          seed=cfg.sampling.seed).draw(cfg.sampling.samples), repeat=5)
    write("sampling", {"g": g, "Q": Q, "floor_standard_normal_s": floor, "truncated_rejection_s": t_rej,
                       "rejection_over_floor": t_rej / floor, "rejection_in_chunks_over_floor": t_chunks / floor,
                       "numpy_only_over_floor": t["numpy"] / floor,
                       "truncated_quantiles_s": t_q, "quantiles_over_floor": t_q / floor, "target_over_floor": 1.3,
                       "sampler_path": Sampler(radii, eta=3.0, truncate=True, seed=1).path,
                       "demo_draw_s": demo_draw, "demo_monte_carlo_s": study.timings["monte_carlo"],
                       "demo_draw_share_of_monte_carlo": demo_draw / study.timings["monte_carlo"]})


if __name__ == "__main__":
    main()
