"""Monte Carlo on a Dask distributed cluster: Q = 1,000,000 on the demo part.

Floor: the same analysis in this process (all cores through the tile threads). Measured: a local
cluster of 2 worker processes with 1 thread each (``distributed.LocalCluster``), the client drawing
the samples and merging the workers' exact per-vertex totals. The results are checked identical.
On one 2-core machine the cluster cannot be faster than the process; the figure is its overhead.
"""

import time

import numpy as np
from _common import write


def main():
    from distributed import LocalCluster

    from core import Envelope, Tolerance, hinge_plate, solve_radii, vertex_normals
    from core.analysis.monte_carlo import monte_carlo
    from core.sampling.sampler import Sampler

    Q = 1_000_000
    part = hinge_plate()
    V = part.vertices
    N = vertex_normals(V, part.faces)
    env = Envelope.around(V, counts=(4, 3, 2), padding=0.02)
    W = env.weights(V)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    radii = solve_radii(env, V, N, lim, mode="statistical", max_radius=10.0, weights=W).radii

    def analyse(scheduler=None):
        t0 = time.perf_counter()
        mc = monte_carlo(W, N, lim, Sampler(radii, truncate=False, seed=0), Q, keep=50, scheduler=scheduler)
        return time.perf_counter() - t0, mc

    t_local, local = analyse()
    with LocalCluster(n_workers=2, threads_per_worker=1, dashboard_address=None) as cluster:
        analyse(cluster.scheduler_address)                       # workers warm (imports, the plan)
        t_cluster, remote = analyse(cluster.scheduler_address)
    same = all(np.array_equal(getattr(local, k), getattr(remote, k), equal_nan=True)
               for k in ("rho", "dev_min", "dev_max", "dev_std", "exceed_prob"))
    write("distributed", {"Q": Q, "V": len(V), "g": env.g, "single_process_s": t_local,
                          "local_cluster_2_workers_s": t_cluster, "cluster_over_single": t_cluster / t_local,
                          "tasks": remote.compute["tasks"], "identical_results": same, "yield": local.yield_})


if __name__ == "__main__":
    main()
