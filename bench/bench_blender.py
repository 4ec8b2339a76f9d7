"""Blender: 100 variants of a 100,000-vertex part written as shape keys, lattice
keys and timeline keyframes, against the Blender calls the job cannot avoid (the floor, same run,
interleaved): adding 100 shape keys and writing the same coordinates, precomputed, into them with
``ShapeKey.points.foreach_set`` (raw access; ``ShapeKey.data`` goes item by item, 25x slower).

Target: under 3 s, and within 3.5x of the floor.
"""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "addon"))
import blender_env  # noqa: E402  (isolated user folder, then bpy)
from _common import best_time, best_times, write  # noqa: E402

K = 100


def main():
    blender_env.install_from_repo()
    import bpy
    from addon_helpers import ext

    core = ext("core")
    bm = ext("pse_addon.scene.mesh")
    bl = ext("pse_addon.scene.lattice")
    bv = ext("pse_addon.scene.variants")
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

    V = len(part.vertices)
    arrays = [(part.vertices + np.asarray(W @ dP[q])).astype(np.float32).ravel() for q in range(K)]

    def floor():
        """The Blender calls the job cannot do without: add the keys, write the precomputed arrays."""
        bv.remove_variants(obj)
        bv.ensure_basis(obj)
        for q, a in enumerate(arrays):
            obj.shape_key_add(name=f"PSE_{q + 1:04d}", from_mix=False).points.foreach_set("co", a)

    def bare_write():                      # into existing keys: the cost of the raw write alone
        for kb, a in zip([kb for kb in obj.data.shape_keys.key_blocks if kb.name.startswith("PSE_")], arrays):
            kb.points.foreach_set("co", a)

    ours()  # warm up (first allocation of key blocks)
    floor()
    t = best_times({"ours": ours, "floor": floor}, rounds=5)
    ours()
    t_bare = best_time(bare_write, repeat=3)
    write("blender_variants", {"vertices": V, "variants": K, "g": env.g, "write_s": t["ours"],
                               "floor_add_and_write_s": t["floor"], "over_floor": t["ours"] / t["floor"],
                               "bare_write_into_existing_keys_s": t_bare,
                               "target_s": 3.0, "target_over_floor": 3.5,
                               "blender": ".".join(map(str, bpy.app.version))})

if __name__ == "__main__":
    main()
