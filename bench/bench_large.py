"""End to end on large parts: ``cli.py run --no-render`` on the hinge plate
meshed to 1,000,000 and 2,000,000 vertices (binary STL), g = 24, Q = 10,000, K = 50.

Measured: wall time and the peak RSS of the whole run (a child process: resource RUSAGE_CHILDREN),
the study's own timings (summary.json), and Blender's floor, which no study setting can remove: a
child that imports the same STL, adds K shape keys (K x V x 12 bytes) and saves a copy of the file
the way the run does, without evaluating the scene (pse_addon/scene/saving.py). Targets: 1.5 GB at 1M,
3 GB at 2M; the run's peak is also given against the floor.
"""

import json
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from _common import ROOT, write

CASES = {"1M": 0.134, "2M": 0.0948}


def write_stl(path, V, F):
    tri = V[F]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rec = np.zeros(len(F), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, tri
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(F)))
        fh.write(rec.tobytes())


def run_child(args, cwd):
    """Run a command line job in a fresh child; return (seconds, peak RSS MB of the child)."""
    code = ("import resource, subprocess, sys, time, json; t0 = time.perf_counter(); "
            "r = subprocess.run(sys.argv[1:]); "
            "print(json.dumps([r.returncode, time.perf_counter() - t0, "
            "resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024]))")
    out = subprocess.run([sys.executable, "-c", code, *args], cwd=cwd, capture_output=True, text=True)
    rc, seconds, rss = json.loads(out.stdout.strip().splitlines()[-1])
    if rc != 0:
        raise RuntimeError(out.stdout + out.stderr)
    return seconds, rss


BLENDER_FLOOR = """
import os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()
import bpy, numpy as np
bpy.ops.wm.read_homefile(use_empty=True)
bpy.ops.wm.stl_import(filepath=sys.argv[1])
part = bpy.context.selected_objects[0]
co = np.empty(len(part.data.vertices) * 3, dtype=np.float32)
part.data.vertices.foreach_get("co", co)
part.shape_key_add(name="Basis")
for k in range(int(sys.argv[2])):
    part.shape_key_add(name=f"k{k}", from_mix=False).points.foreach_set("co", co)
import importlib.util
spec = importlib.util.spec_from_file_location("saving", sys.argv[4])
saving = importlib.util.module_from_spec(spec)
spec.loader.exec_module(saving)
saving.save_copy_unevaluated(sys.argv[3])                  # as the run saves
os._exit(0)
"""


def main():
    from core import hinge_plate

    runs = []
    for name, spacing in CASES.items():
        part = hinge_plate(spacing=spacing)
        with tempfile.TemporaryDirectory() as tmp:
            write_stl(Path(tmp) / "part.stl", part.vertices, part.faces)
            cli = [sys.executable, str(ROOT / "pse_addon" / "cli.py"), "run",
                   str(ROOT / "presets" / "hinge_plate_six_sigma.toml"), "--mesh", "part.stl", "--no-render",
                   "--samples", "10000", "--variants", "50", "--allow-large", "--quiet"]
            seconds, rss = run_child([*cli, "--out", "study"], tmp)
            _, floor = run_child([sys.executable, "-c", BLENDER_FLOOR, "part.stl", "50", "floor.blend",
                                  str(ROOT / "pse_addon" / "scene" / "saving.py")], tmp)
            summary = json.loads((Path(tmp) / "study" / "summary.json").read_text())
            blend_mb = (Path(tmp) / "study" / "study.blend").stat().st_size / 2**20
        V = len(part.vertices)
        runs.append({"case": name, "vertices": V, "wall_s": seconds, "peak_rss_mb": rss,
                     "blender_floor_rss_mb": floor, "peak_over_blender_floor": rss / floor,
                     "target_peak_rss_mb": 1536 if name == "1M" else 3072,
                     "study_timings_s": summary["timings_s"], "study_blend_mb": blend_mb,
                     "shape_keys_mb": 50 * V * 12 / 2**20, "messages": summary["messages"]})
        print(runs[-1], flush=True)
    write("large", {"runs": runs})


if __name__ == "__main__":
    main()
