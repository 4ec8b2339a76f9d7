"""Display exaggeration: the part shows nominal + F (variant - nominal) in the
viewport, renders and a saved file opened in a Blender without the extension; the shape keys, the
bundle and every statistic stay true."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest
from addon_helpers import evaluated, ext

core = ext("core")


def test_exaggeration_is_display_only_and_plays_in_a_plain_blender(part, demo_geometry, tmp_path):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    assert part.pse.exaggeration >= 1.0                       # chosen automatically
    part.pse.exaggeration = 25.0
    res = ext("pse_addon.scene.store").load_results(part)
    env = res["envelope"]
    V = demo_geometry.vertices
    W = env.weights(V)
    true = {f: env.deform(V, res["displacements"][f - 1], weights=W) for f in (2, 5)}
    for f, shape in true.items():
        co, _ = evaluated(part, f)
        np.testing.assert_allclose(co, V + 25.0 * (shape - V), atol=2e-3)
        kb = part.data.shape_keys.key_blocks[f"PSE_{f:04d}"]
        key = np.empty(len(V) * 3, dtype=np.float32)
        kb.data.foreach_get("co", key)
        np.testing.assert_allclose(key.reshape(-1, 3), shape, atol=2e-4)   # the shape key is the true variant
    assert res["summary"]["display"]["exaggeration"] > 0
    path = tmp_path / "shown.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    script = f"""
import json, os, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()
import bpy, numpy as np
bpy.ops.wm.open_mainfile(filepath={str(path)!r})
obj = bpy.data.objects[{part.name!r}]
out = {{"addon": hasattr(bpy.types.Object, "pse")}}
for f in (2, 5):
    bpy.context.scene.frame_set(f)
    e = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = e.to_mesh(); co = np.empty(len(me.vertices) * 3, np.float32); me.vertices.foreach_get("co", co)
    out[str(f)] = co.tolist(); e.to_mesh_clear()
print("RESULT" + json.dumps(out))
"""
    env_vars = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    run = subprocess.run([sys.executable, "-c", script], env=env_vars, capture_output=True, text=True, timeout=300)
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, run.stdout[-2000:] + run.stderr[-2000:]
    got = json.loads(line[0][6:])
    assert not got["addon"]
    for f, shape in true.items():
        np.testing.assert_allclose(np.reshape(got[str(f)], (-1, 3)), V + 25.0 * (shape - V), atol=2e-3)


@pytest.mark.parametrize("dev,size,expected", [(0.6, 150.0, 5.0), (0.07, 150.0, 20.0), (0.011, 150.0, 200.0),
                                               (5.0, 150.0, 1.0), (0.0, 150.0, 1.0)])
def test_auto_exaggeration_is_a_1_2_5_step(dev, size, expected):
    assert core.study.pipeline.auto_exaggeration(dev, size) == expected


def test_the_nominal_ghost_is_the_nominal_outline_and_can_be_hidden(part, demo_geometry):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    names = ext("pse_addon.names")
    ghost = bpy.data.objects[names.ghost_name(part.name)]
    assert ghost.parent == part and not ghost.hide_render
    co = np.empty(len(ghost.data.vertices) * 3, dtype=np.float32)
    ghost.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    # The outline's vertices: nominal vertices on the boundary (a few percent of the part's).
    gap = np.array([np.abs(demo_geometry.vertices - p).max(axis=1).min() for p in co[::5]])
    assert gap.max() < 1e-4 and 0 < len(co) < 0.2 * len(demo_geometry.vertices)
    F = np.asarray(demo_geometry.faces)                  # boundary edges counted independently
    pairs = np.sort(np.vstack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    _, counts = np.unique(pairs, axis=0, return_counts=True)
    assert len(ghost.data.edges) == int((counts == 1).sum()) and len(ghost.data.polygons) == 0
    bpy.context.scene.frame_set(3)                                                     # whatever the frame
    e = ghost.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = e.to_mesh()
    outline = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", outline)
    e.to_mesh_clear()
    outline = outline.reshape(-1, 3)
    assert 0 < len(outline) < len(demo_geometry.vertices) * 3                          # tubes along the edges
    lo, hi = demo_geometry.vertices.min(axis=0), demo_geometry.vertices.max(axis=0)
    assert np.all(outline >= lo - 1.0) and np.all(outline <= hi + 1.0)
    part.pse.show_ghost = False
    assert ghost.hide_render and ghost.hide_viewport
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert names.ghost_name(part.name) not in bpy.data.objects
    assert not [t for t in bpy.data.node_groups if t.get(names.MARK)]
