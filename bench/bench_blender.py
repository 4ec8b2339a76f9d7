"""Blender: 100 variants of a 100,000-vertex part written as shape keys, lattice
keys and timeline keyframes, against the bare ``foreach_set`` of the same
arrays into existing shape keys (the floor, same run).

Target (DESIGN.md section 5): under 3 s, and within 3.5x of the floor.
"""

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "addon"))
import blender_env  # noqa: E402  (isolated user folder, then bpy)

from _common import write  # noqa: E402

K = 100


def main():
    blender_env.install_from_repo()
    import bpy
    from addon_helpers import ext

    core = ext("core")
    bm = ext("pse_addon.bridge_mesh")
    bl = ext("pse_addon.bridge_lattice")
    bv = ext("pse_addon.bridge_variants")
    scene = blender_env.fresh_scene()
    scene.unit_settings.scale_length = 0.001
    part = core.hinge_plate(spacing=0.425)
    obj = bm.create_part_object("bench", part.vertices, part.faces, scene)
    env = core.Envelope.around(part.vertices, (2, 3, 4), padding=0.02)
    W = env.weights(part.vertices)
    dP = np.random.default_rng(0).normal(scale=0.5, size=(K, env.g, 3))
    lattice = bl.ensure_lattice(obj, env, 1.0)

    def ours():
        bv.write_variants(obj, lattice, env, W, dP, 1.0, scene)

    ours()  # warm up (first allocation of key blocks)
    t_ours = []
    for _ in range(3):
        t0 = time.perf_counter()
        ours()
        t_ours.append(time.perf_counter() - t0)
    # Floor: the same coordinates, precomputed, written into the existing keys.
    V = len(part.vertices)
    arrays = [(part.vertices + np.asarray(W @ dP[q])).astype(np.float32).ravel() for q in range(K)]
    blocks = [kb for kb in obj.data.shape_keys.key_blocks if kb.name.startswith("PSE_")]
    t_floor = []
    for _ in range(3):
        t0 = time.perf_counter()
        for kb, a in zip(blocks, arrays):
            kb.data.foreach_set("co", a)
        t_floor.append(time.perf_counter() - t0)
    best, floor = min(t_ours), min(t_floor)
    write("blender_variants", {"vertices": V, "variants": K, "g": env.g, "write_s": best,
                               "floor_foreach_set_s": floor, "over_floor": best / floor,
                               "target_s": 3.0, "target_over_floor": 3.5,
                               "blender": ".".join(map(str, bpy.app.version))})


if __name__ == "__main__":
    main()
