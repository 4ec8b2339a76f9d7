"""Monte Carlo analysis: Q = 10,000 samples on V = 100,000 vertices, g = 64.

Measured in the same process as its floor, the bare float32 product A @ dP
for the same shapes (chunked over Q with a preallocated output, as fast as
numpy does it). Targets (DESIGN.md section 5): analysis within 1.5x of the
floor; peak RSS under 1.5 GB and flat in Q (each Q runs in a fresh process).
"""

import json
import resource
import subprocess
import sys
import time

import numpy as np

from _common import write


def child(Q: int, mode: str) -> dict:
    from core import Envelope, Tolerance, deformation_matrix, hinge_plate, solve_radii, vertex_normals
    from core.analysis import monte_carlo
    from core.sampling import Sampler

    part = hinge_plate(spacing=0.425)
    V = part.vertices
    N = vertex_normals(V, part.faces)
    env = Envelope.around(V, counts=(4, 4, 4), padding=0.02)
    W = env.weights(V)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    radii = solve_radii(env, V, N, lim, mode=mode, max_radius=10.0, weights=W).radii
    truncate = mode == "worst_case"
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    def floor():
        A = deformation_matrix(W, N, dtype=np.float32)
        X = np.ascontiguousarray(Sampler(radii, truncate=truncate, seed=0).draw(512).reshape(512, -1).T,
                                 dtype=np.float32)
        out = np.empty((len(V), 512), dtype=np.float32)
        t0 = time.perf_counter()
        for _ in range(-(-Q // 512)):
            np.matmul(A, X, out=out)
        return time.perf_counter() - t0

    # Alternate floor and analysis, best of three each: the machine is noisy.
    t_floor = best = float("inf")
    for _ in range(3):
        t_floor = min(t_floor, floor())
        t0 = time.perf_counter()
        mc = monte_carlo(W, N, lim, Sampler(radii, truncate=truncate, seed=0), Q, keep=50)
        best = min(best, time.perf_counter() - t0)
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"Q": Q, "V": len(V), "g": env.g, "mode": mode, "analysis_s": best, "floor_gemm_s": t_floor,
            "analysis_over_floor": best / t_floor, "target_ratio": 1.5, "yield": mc.yield_,
            "peak_rss_mb": rss, "rss_before_analysis_mb": rss_before, "target_peak_rss_mb": 1536}


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        print(json.dumps(child(int(sys.argv[2]), sys.argv[3])))
        return
    runs = []
    for mode in ("statistical", "worst_case"):
        for Q in (2000, 10000, 30000) if mode == "statistical" else (10000,):
            out = subprocess.run([sys.executable, __file__, "--child", str(Q), mode],
                                 capture_output=True, text=True, check=True)
            runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
            print(runs[-1], flush=True)
    rss = [r["peak_rss_mb"] for r in runs if r["mode"] == "statistical"]
    write("analysis", {"runs": runs, "peak_rss_growth_2k_to_30k_mb": rss[-1] - rss[0]})


if __name__ == "__main__":
    main()
