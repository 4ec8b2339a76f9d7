"""Monte Carlo analysis against the bare float32 GEMM of the same shapes.

Cases: 100,000 vertices, g = 64 (4x4x4) and 1,000,000 vertices, g = 24 (4x3x2); Q = 10,000.
The floor is the fastest bare product ``D = dP A^T`` of all deviations this machine gives,
measured in the same process and interleaved with the analysis (best of three each): the smallest of
(a) numpy's own threaded GEMM over all vertices (Q in slabs of 512, preallocated output) and
(b) tiles of 1024 samples x 2048 vertices or x the analysis's block (512), one thread per core,
products only. Like the floor, which is given A, the analysis is given its tile plan (the scaled
blocks of A), as a study builds it once for all its analyses; the plan's build is timed apart and the
ratio with it is written too. The analysis takes the fused kernel where it runs (the tiles computed
and folded in registers, ``core/native/gemm_fold.c``); beside it are timed the same analysis with
numpy's GEMM and the compiled one-pass fold (the fused kernel held out), and with numpy's GEMM and
its four-pass fold (``PSE_NATIVE=0``). Target: the analysis within 1.2x of the floor. Peak RSS is read per case (each
runs in a fresh process) and must stay flat in Q.
"""

import json
import os
import resource
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from _common import write

CASES = {"100k_g64": (100_000, (4, 4, 4)), "1M_g24": (1_000_000, (4, 3, 2))}


def floor_whole(A, X):
    """(a): numpy's threaded GEMM, all vertices, 512 samples at a time."""
    out = np.empty((min(len(A), 200_000), 512), dtype=np.float32)
    t0 = time.perf_counter()
    for s in range(0, len(X), 512):
        Xs = np.ascontiguousarray(X[s:s + 512].T)
        for lo in range(0, len(A), len(out)):
            hi = min(len(A), lo + len(out))
            np.matmul(A[lo:hi], Xs[:, : len(out)], out=out[: hi - lo, : Xs.shape[1]])
    return time.perf_counter() - t0


def floor_tiles(A, X, workers, chunk=1024, block=2048):
    """(b): the analysis's tiles, products only."""
    from core.runtime import threads
    blocks = [np.ascontiguousarray(A[lo:lo + block].T) for lo in range(0, len(A), block)]
    bufs = [np.empty((chunk, block), dtype=np.float32) for _ in range(workers)]

    def work(w, Xc):
        for b in range(w, len(blocks), workers):
            np.matmul(Xc, blocks[b], out=bufs[w][: len(Xc), : blocks[b].shape[1]])

    t0 = time.perf_counter()
    with threads.limited(1 if workers > 1 else None), ThreadPoolExecutor(workers) as pool:
        for s in range(0, len(X), chunk):
            Xc = X[s:s + chunk]
            list(pool.map(lambda w, Xc=Xc: work(w, Xc), range(workers)))
    return time.perf_counter() - t0


def child(case: str, Q: int) -> dict:
    from core import Envelope, Tolerance, deformation_matrix, solve_radii
    from core.analysis import tile_reductions as tile_kernel
    from core.analysis.monte_carlo import monte_carlo
    from core.analysis.tiles import DENSE_BLOCK, TilePlan, worker_count
    from core.runtime import threads
    from core.sampling.sampler import Sampler

    V_count, counts = CASES[case]
    rng = np.random.default_rng(0)
    V = rng.random((V_count, 3)) * [200.0, 120.0, 30.0]
    N = rng.normal(size=(V_count, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    env = Envelope.around(V, counts=counts, padding=0.02)
    W = env.weights(V)
    lim = Tolerance.symmetric(1.0).resolve(V_count)
    radii = solve_radii(env, V, N, lim, mode="statistical", max_radius=10.0, weights=W).radii
    A = deformation_matrix(W, N, dtype=np.float32)
    X = np.ascontiguousarray(Sampler(radii, truncate=False, seed=0).draw(Q).reshape(Q, -1), dtype=np.float32)
    workers = worker_count(10**6)
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t_whole = t_tiles = t_tiles_block = best = t_plan = t_numpy = t_unfused = float("inf")
    main_case = Q == 10_000
    for _ in range(3):                      # interleaved, best of three: the machine is noisy
        t_whole = min(t_whole, floor_whole(A, X))
        t_tiles = min(t_tiles, floor_tiles(A, X, workers))
        t_tiles_block = min(t_tiles_block, floor_tiles(A, X, workers, block=DENSE_BLOCK))
        plan = mc = None                    # one plan in memory at a time (peak RSS)
        t0 = time.perf_counter()
        plan = TilePlan(W, N, lim)
        t_plan = min(t_plan, time.perf_counter() - t0)
        t0 = time.perf_counter()
        mc = monte_carlo(W, N, lim, Sampler(radii, truncate=False, seed=0), Q, keep=50, plan=plan)
        best = min(best, time.perf_counter() - t0)
        if main_case:
            setting = os.environ.get("PSE_NATIVE")
            os.environ["PSE_NATIVE"] = "0"
            t0 = time.perf_counter()
            mc_numpy = monte_carlo(W, N, lim, Sampler(radii, truncate=False, seed=0), Q, keep=50, plan=plan)
            t_numpy = min(t_numpy, time.perf_counter() - t0)
            if setting is None:
                del os.environ["PSE_NATIVE"]
            else:
                os.environ["PSE_NATIVE"] = setting
            fused_max, tile_kernel.FUSED_MAX_K = tile_kernel.FUSED_MAX_K, 0
            t0 = time.perf_counter()
            mc_unfused = monte_carlo(W, N, lim, Sampler(radii, truncate=False, seed=0), Q, keep=50, plan=plan)
            t_unfused = min(t_unfused, time.perf_counter() - t0)
            tile_kernel.FUSED_MAX_K = fused_max
            assert mc_numpy.compute["fold"].startswith("numpy") and mc.compute["fold"].startswith("native")
            assert mc_unfused.compute["tiles"] == "numpy's GEMM, then the fold"
            # the one-pass fold gives numpy's bits; the fused tiles sum in their own order
            assert (mc_numpy.rho == mc_unfused.rho).all() and (mc_numpy.dev_max == mc_unfused.dev_max).all()
            assert np.allclose(mc.rho, mc_numpy.rho, rtol=1e-5, atol=0)
            del mc_numpy, mc_unfused
    floor = min(t_whole, t_tiles, t_tiles_block)
    return {"case": case, "Q": Q, "V": V_count, "g": env.g, "threads": workers, "fold": mc.compute["fold"],
            "tiles": mc.compute["tiles"],
            "analysis_s": best, "plan_s": t_plan, "floor_gemm_s": floor, "floor_whole_gemm_s": t_whole,
            "floor_tiled_gemm_s": t_tiles, f"floor_tiled_{DENSE_BLOCK}_gemm_s": t_tiles_block,
            "analysis_over_floor": best / floor, "analysis_with_plan_over_floor": (best + t_plan) / floor,
            "analysis_numpy_fold_s": t_numpy if main_case else None,
            "numpy_fold_over_floor": t_numpy / floor if main_case else None, "target_ratio": 1.2,
            "analysis_unfused_s": t_unfused if main_case else None,
            "unfused_over_floor": t_unfused / floor if main_case else None,
            "yield": mc.yield_, "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "rss_before_analysis_mb": rss_before, "blas_threads": threads.blas_threads()}


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        print(json.dumps(child(sys.argv[2], int(sys.argv[3]))))
        return
    from core import native
    runs = []
    cases = [("100k_g64", 10_000, None), ("1M_g24", 10_000, None), ("100k_g64", 2_000, None),
             ("100k_g64", 30_000, None)]
    if native._has_avx512():
        # What a CPU without AVX-512 gets (most desktops): numpy's BLAS and the kernels held to AVX2.
        cases.append(("1M_g24", 10_000, {"OPENBLAS_CORETYPE": "Haswell", "PSE_NATIVE": "avx2"}))
    for case, Q, env in cases:
        out = subprocess.run([sys.executable, __file__, "--child", case, str(Q)], env={**os.environ, **(env or {})},
                             capture_output=True, text=True, check=True)
        runs.append({**json.loads(out.stdout.strip().splitlines()[-1]), "env": env})
        print(runs[-1], flush=True)
    rss = {r["Q"]: r["peak_rss_mb"] - r["rss_before_analysis_mb"] for r in runs if r["case"] == "100k_g64"}
    write("analysis", {"runs": runs, "analysis_rss_growth_2k_to_30k_mb": rss[30_000] - rss[2_000]})


if __name__ == "__main__":
    main()
