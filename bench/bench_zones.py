"""Influence radii for V = 100,000 constraints, g = 64, 512 and 1000, both modes, max_volume.

Targets: under 2 s for g = 64 and under 20 s for g = 512
on this 2-core machine, under 5 s for g = 1000. The floor is building W for the same points (measured
in the same run), reported beside the absolute figures. Each case also records
the size estimate of ``core.runtime.budget`` (weights + zones, the figure a study is
refused on above its limits) beside the measured weights + zones time.

Each case is solved a second time with the plain constraint generation (``Strategy`` ``PLAIN``: first
working set of 8 rows per column, rows pruned below 0.9 utilization, cold restarts, no near-active
rows, no early end of a round, no columns held at their caps): the log-volumes must agree within 1e-6.
"""

import time

import numpy as np
from _common import best_time, write

from core import Envelope, hinge_plate, solve_radii, vertex_normals
from core.runtime.budget import estimate_study
from core.zones import solvers as zone_solvers


def main():
    part = hinge_plate(spacing=0.425)
    pts = part.vertices
    normals = vertex_normals(pts, part.faces)
    out = {"vertices": len(pts), "cases": []}
    for counts in [(4, 4, 4), (8, 8, 8), (10, 10, 10)]:
        env = Envelope.around(pts, counts=counts, padding=0.02)
        t_w = best_time(lambda env=env: env.weights(pts), repeat=2)
        for mode in ("worst_case", "statistical"):
            t0 = time.perf_counter()
            res = solve_radii(env, pts, normals, 1.0, mode=mode, max_radius=10.0)
            total = time.perf_counter() - t0
            t0 = time.perf_counter()
            before = solve_radii(env, pts, normals, 1.0, mode=mode, max_radius=10.0, strategy=zone_solvers.PLAIN)
            t_before = time.perf_counter() - t0
            out["cases"].append({
                "g": env.g, "mode": mode, "seconds": total, "weights_floor_s": t_w,
                "over_weights_floor": total / t_w,
                "target_s": {64: 2.0, 512: 20.0}.get(env.g, 5.0),
                "rounds": res.rounds, "constraints_used": res.n_constraints,
                "ipm_iterations": res.iterations, "kkt": res.kkt_residual,
                "max_utilization": float(np.nanmax(res.utilization)), "status": res.status,
                "radius_min": float(res.radii.min()), "radius_max": float(res.radii.max()),
                "log_volume": res.objective_value,
                "plain_strategy_log_volume": before.objective_value,
                "log_volume_difference": abs(res.objective_value - before.objective_value),
                "log_volume_tolerance": 1e-6,
                "plain_strategy_s": t_before, "plain_strategy_rounds": before.rounds,
                "plain_strategy_ipm_iterations": before.iterations,
                "budget_estimate_s": estimate_study(len(pts), counts, mode).seconds,
                "estimate_over_measured": estimate_study(len(pts), counts, mode).seconds / (total + t_w),
            })
            print(out["cases"][-1], flush=True)
    write("zones", out)


if __name__ == "__main__":
    main()
