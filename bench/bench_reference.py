"""Monte Carlo with a deviation reference against the nominal reference.

Q = 10,000 samples on V = 100,000 vertices, g = 64, statistical zones; the
best-fit and the 3-2-1 locator references against the nominal one on the same
shapes, interleaved, best of three each. Target: at most 1.2x the nominal
(the projection is applied once to the deviation matrix, never per sample).
Also the one-off cost of building the reference (Theta) and its zone solve.
"""

import time
import tomllib

import numpy as np
from _common import ROOT, write


def main():
    from core import Envelope, Tolerance, hinge_plate, solve_radii, vertex_normals
    from core.analysis.monte_carlo import monte_carlo
    from core.reference.datums import best_fit, locators, resolve_points
    from core.sampling.sampler import Sampler

    part = hinge_plate(spacing=0.425)
    V = part.vertices
    N = vertex_normals(V, part.faces)
    env = Envelope.around(V, counts=(4, 4, 4), padding=0.02)
    W = env.weights(V)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    locs = tomllib.loads((ROOT / "presets" / "hinge_plate_gap.toml").read_text())["reference"]["locators"]
    t0 = time.perf_counter()
    refs = {"best_fit": best_fit(W, N, V, lim.required)}
    t_bf = time.perf_counter() - t0
    t0 = time.perf_counter()
    refs["locators"] = locators(env, resolve_points(locs, V, N, part.groups))
    t_loc = time.perf_counter() - t0
    radii = solve_radii(env, V, N, lim, mode="statistical", max_radius=10.0, weights=W).radii
    Q = 10_000

    def run(ref):
        t0 = time.perf_counter()
        monte_carlo(W, N, lim, Sampler(radii, truncate=False, seed=0), Q, reference=ref, points=V)
        return time.perf_counter() - t0

    best = {"nominal": np.inf, "best_fit": np.inf, "locators": np.inf}
    for _ in range(3):
        best["nominal"] = min(best["nominal"], run(None))
        for name, ref in refs.items():
            best[name] = min(best[name], run(ref))
    zones = {}
    for name, ref in [("nominal", None)] + list(refs.items()):
        t0 = time.perf_counter()
        solve_radii(env, V, N, lim, mode="worst_case", max_radius=10.0, weights=W, reference=ref)
        zones[name] = time.perf_counter() - t0
    write("reference", {
        "V": len(V), "g": env.g, "Q": Q, "monte_carlo_s": best,
        "over_nominal": {k: best[k] / best["nominal"] for k in refs}, "target_ratio": 1.2,
        "build_reference_s": {"best_fit": t_bf, "locators": t_loc}, "zones_worst_case_s": zones,
    })


if __name__ == "__main__":
    main()
