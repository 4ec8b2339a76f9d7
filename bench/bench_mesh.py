"""Mesh phase at 1,000,000 vertices: the study's checks of the part (areas,
normals, orientation; core.geometry.mesh.check_mesh, which computes areas and normals once) against building
W for the same vertices (Bezier 4x3x2, g = 24), measured in the same run, best of three, interleaved.
Target: the mesh phase no slower than building W.
"""

import time

from _common import write


def main():
    from core import hinge_plate
    from core.envelope.volume import Envelope
    from core.geometry.mesh import check_mesh, orientation_report

    part = hinge_plate(spacing=0.134)
    V, F = part.vertices, part.faces
    env = Envelope.around(V, counts=(4, 3, 2), padding=0.02)
    t_mesh = t_orient = t_w = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        check_mesh(V, F)
        t_mesh = min(t_mesh, time.perf_counter() - t0)
        t0 = time.perf_counter()
        orientation_report(F, len(V))
        t_orient = min(t_orient, time.perf_counter() - t0)
        t0 = time.perf_counter()
        env.weights(V)
        t_w = min(t_w, time.perf_counter() - t0)
    write("mesh", {"vertices": len(V), "faces": len(F), "mesh_phase_s": t_mesh, "of_which_orientation_s": t_orient,
                   "build_W_g24_s": t_w, "mesh_over_W": t_mesh / t_w, "target_ratio": 1.0})


if __name__ == "__main__":
    main()
