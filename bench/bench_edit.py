"""Edit Control Net, live update: a 100,000-vertex part with g = 64 (4 x 4 x 4
Bezier), one lattice point moved per update, against the bare ``W @ dP`` of the same shapes (the
floor, same run, interleaved: the faster of W by rows and W by columns, the session's layout).

Measured: the update itself (lattice points -> dP -> the edited shape key, deviations, rho, the heat
map colours and the zone spheres; one moved point adds one column of W) and the round trip a script
sees (``co_deform``, then a depsgraph update that runs the handler, and the one that re-evaluates
the part with its heat-map modifier). Target: the round trip within 50 ms.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "addon"))
import blender_env  # noqa: E402  (isolated user folder, then bpy)
from _common import best_times, write  # noqa: E402


def main():
    blender_env.install_from_repo()
    import bpy
    from addon_helpers import ext, make_part

    core = ext("core")
    edit_net = ext("pse_addon.edit.session")
    scene = blender_env.fresh_scene()
    geo = core.hinge_plate(spacing=0.425)
    part = make_part(scene, geo, name="bench")
    part.pse.counts = (4, 4, 4)
    part.pse.influence_groups = False
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    session = edit_net.session_of(part)
    lat = bpy.data.objects[session.lattice]
    rng = np.random.default_rng(0)
    g = len(session.radii)
    step = [0]

    def round_trip():
        b = int(rng.integers(g))
        co = list(session.rest[b] + rng.normal(scale=0.002, size=3))
        lat.data.points[b].co_deform = co
        bpy.context.view_layer.update()          # the handler writes the edited shape ...
        bpy.context.view_layer.update()          # ... and the part (with its heat map) is evaluated
        step[0] += 1

    def update_only():
        b = int(rng.integers(g))
        lat.data.points[b].co_deform = list(session.rest[b] + rng.normal(scale=0.002, size=3))
        edit_net.update(part)

    round_trip()
    W = session.weights                      # stored by columns (Fortran order)
    Wc = np.ascontiguousarray(W)             # the same by rows
    dP = rng.normal(scale=0.3, size=(g, 3))
    out, outT = np.empty((W.shape[0], 3)), np.empty((3, W.shape[0]))
    # The floor: the faster bare product, by rows or by columns (the session's layout).
    t = best_times({"rows": lambda: np.matmul(Wc, dP, out=out), "columns": lambda: np.matmul(dP.T, W.T, out=outT),
                    "update": update_only, "trip": round_trip}, rounds=15)
    floor, t_update, t_trip = min(t["rows"], t["columns"]), t["update"], t["trip"]
    assert session.displacements is not None
    bpy.ops.pse.edit_end(keep=False)
    write("edit_net", {"vertices": len(geo.vertices), "g": g, "floor_W_at_dP_s": floor,
                       "W_at_dP_rows_s": t["rows"], "W_at_dP_columns_s": t["columns"],
                       "update_s": t_update, "update_over_floor": t_update / floor,
                       "round_trip_s": t_trip, "round_trip_over_floor": t_trip / floor, "target_round_trip_s": 0.05,
                       "weights_dtype": str(W.dtype), "blender": ".".join(map(str, bpy.app.version))})


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"bench_edit: {time.perf_counter() - t0:.1f} s")
