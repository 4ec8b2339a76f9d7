"""Legends in every render: a colour bar with its quantity, unit and limits, the
variant number and rho of the frame, and the exaggeration — drawn by Blender itself (a camera-parented
object with Geometry Nodes text), so a plain Blender with no extension and no matplotlib renders it."""

import os
import subprocess
import sys

import bpy
import numpy as np
import pytest
from addon_helpers import ext
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

legend = ext("pse_addon.scene.legend")
render = ext("pse_addon.jobs.render")
names = ext("pse_addon.names")
store = ext("pse_addon.scene.store")
colormaps = ext("pse_addon.scene.colormaps")


def _evaluated_world(obj):
    e = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = e.to_mesh()
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    M = np.array(e.matrix_world)
    e.to_mesh_clear()
    co = co.reshape(-1, 3)
    return co @ M[:3, :3].T + M[:3, 3]


def _turntable(scene, part, frames=6, resolution=(320, 240)):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    return render.setup_turntable(scene, part, frames=frames, resolution=resolution)


def test_the_legend_follows_the_frame_and_stays_in_the_image(scene, part):
    cam = _turntable(scene, part)
    obj = legend.find_legend()
    assert obj is not None and obj.parent == cam and obj.get("pse_part") == part.name
    info = legend.load_info(part)
    res = store.load_results(part)
    K = res["n_variants"]
    np.testing.assert_allclose(info["rho"], res["rho"][:K])
    assert info["exaggeration"] == pytest.approx(part.pse.exaggeration)
    bar_points = len(obj.data.vertices)
    shapes = {}
    for f in (1, 2, 4):
        scene.frame_set(f)
        world = _evaluated_world(obj)
        assert len(world) > bar_points                     # the text is there
        ndc = np.array([tuple(world_to_camera_view(scene, cam, Vector(p))) for p in world[::7]])
        # Inside the image at every frame although the lens shift is keyed per frame, and in front
        # of the part (nearer than the clip start's few multiples).
        assert ndc[:, 0].min() > 0.0 and ndc[:, 0].max() < 1.0, f
        assert ndc[:, 1].min() > 0.0 and ndc[:, 1].max() < 1.0, f
        assert np.all(ndc[:, 2] > cam.data.clip_start) and np.all(ndc[:, 2] < 10 * cam.data.clip_start)
        shapes[f] = world
    # The variant line changes with the frame ("variant 1" / "variant 2" and their rho).
    assert any(len(shapes[1]) != len(shapes[f]) or not np.allclose(shapes[1], shapes[f]) for f in (2, 4))


def test_the_legend_says_what_the_heat_map_shows(scene, part):
    _turntable(scene, part)
    obj = legend.find_legend()
    assert obj["pse_heatmap"] == "DEVIATION"
    part.pse.heatmap = "RISK"
    obj = legend.find_legend()
    assert obj["pse_heatmap"] == "RISK"
    tree = obj.modifiers["PSE legend"].node_group
    strings = {n.string for n in tree.nodes if n.bl_idname == "FunctionNodeInputString"}
    assert {"probability", "tolerance (%)"} <= strings
    assert not [n for n in tree.nodes if n.bl_idname == "GeometryNodeInputSceneTime"]   # a static map
    part.pse.heatmap = "DEVIATION"
    part.pse.exaggeration = 20.0
    tree = legend.find_legend().modifiers["PSE legend"].node_group
    strings = {n.string for n in tree.nodes if n.bl_idname == "FunctionNodeInputString"}
    assert "deformation \u00d7 20" in strings
    assert {"deviation (mm)", "from nominal", "along the normal"} <= strings
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert legend.find_legend() is None and legend.load_info(part) is None


def test_ticks_name_the_limits_in_mm_or_as_ratios():
    info = {"lower": [-0.7, -0.7], "upper": [0.7, 0.7], "exaggeration": 10.0, "reference": "best_fit",
            "risk_peak": 0.004, "std_peak": 0.31, "samples": 5000, "rho": [0.5]}
    c = legend.content(info, "DEVIATION")
    assert [t[1] for t in c["ticks"]] == ["\u22120.70", "\u22120.35", "0", "+0.35", "+0.70"]
    assert [t[2] for t in c["ticks"]] == [True, False, False, False, True]       # the limits are marked
    assert "after best fit" in c["title"] and "deviation (mm)" in c["title"] and c["dynamic"]
    assert c["note"] == "deformation \u00d7 10"
    varied = dict(info, lower=[-1.0, -0.5], upper=[0.5, 1.0])
    c = legend.content(varied, "DEVIATION")
    assert [t[1] for t in c["ticks"]][0] == "\u22121" and "limits 0.5\u20131 mm" in c["title"]
    c = legend.content(info, "RISK")
    assert c["ticks"][-1][1] == "0.4" and "tolerance (%)" in c["title"] and not c["dynamic"]
    assert "5000 samples" in c["line"]
    c = legend.content(info, "STD")
    assert c["ticks"][-1][1] == "0.31"


def test_a_plain_blender_renders_the_legend(scene, part, tmp_path):
    _turntable(scene, part)
    path = tmp_path / "legend.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    png = tmp_path / "frame.png"
    script = f"""
import os, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()
import bpy
bpy.ops.wm.open_mainfile(filepath={str(path)!r})
sc = bpy.context.scene
sc.frame_set(3)
sc.render.filepath = {str(png)!r}
bpy.ops.render.render(write_still=True)
print("ADDON", hasattr(bpy.types.Object, "pse"))
"""
    env_vars = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    run = subprocess.run([sys.executable, "-c", script], env=env_vars, capture_output=True, text=True, timeout=300)
    assert "ADDON False" in run.stdout, run.stdout[-2000:] + run.stderr[-2000:]
    img = bpy.data.images.load(str(png))
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    rgb = px.reshape(h, w, 4)[::-1, :, :3]          # row 0 at the top
    # The colour bar: red at the upper-limit end, blue at the lower-limit end, grey in the middle.
    aspect = w / h
    column = rgb[:, int(round(w * (0.5 + 0.5 * sum(legend.BAR_X))))]
    y0, y1 = legend._bar_span(aspect)
    row = lambda y: int(round((0.5 - y * aspect) * h))  # noqa: E731  (image widths -> pixel row)
    high, low, middle = column[row(y1) + 3], column[row(y0) - 3], column[row(0.5 * (y0 + y1)) + 2]
    assert high[0] > high[2] + 0.15, high            # red
    assert low[2] > low[0] + 0.15, low               # blue
    assert np.ptp(middle) < 0.1, middle              # near white / grey
    # Ink in the top-left corner (the variant line) and the top-right (the exaggeration).
    top = rgb[: int(w * legend.BAND_TOP)]
    assert (top[:, : w // 3].max(axis=2) < 0.6).sum() > 30
    assert (top[:, 2 * w // 3:].max(axis=2) < 0.6).sum() > 30


def test_a_users_object_named_like_the_camera_is_left_alone(scene, part):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    mine = bpy.data.objects.new(names.CAMERA, None)
    scene.collection.objects.link(mine)
    with pytest.raises(ValueError, match="did not make: rename it"):
        render.setup_turntable(scene, part, frames=2, resolution=(64, 48))
    assert bpy.data.objects.get(names.CAMERA) == mine and legend.find_legend() is None
    mine.name = "my_camera"
    render.setup_turntable(scene, part, frames=2, resolution=(64, 48))
    again = render.setup_turntable(scene, part, frames=2, resolution=(64, 48))   # its own: replaced
    assert again.name == names.CAMERA and "my_camera" in bpy.data.objects
    assert sum(1 for o in bpy.data.objects if o.name.startswith(names.CAMERA)) == 1


def test_colour_map_is_the_piecewise_linear_ramp_in_float32():
    x = np.array([-0.5, 0.0, 0.1, 0.25, 0.3, 0.49, 0.5, 0.77, 1.0, 1.7, np.nan])
    got = colormaps.apply(colormaps.DIVERGING, x)
    assert got.dtype == np.float32 and got.shape == (len(x), 4)
    expect = []
    for v in np.clip(np.nan_to_num(x, nan=0.0), 0.0, 1.0):   # plain formula: the stop pair around v
        (p0, c0), (p1, c1) = next((a, b) for a, b in zip(colormaps.DIVERGING, colormaps.DIVERGING[1:])
                                  if a[0] <= v <= b[0])
        w = (v - p0) / (p1 - p0)
        expect.append((1 - w) * np.array(c0) + w * np.array(c1))
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-7)
    assert colormaps.apply(colormaps.SEQUENTIAL, np.zeros((2, 3))).shape == (2, 3, 4)
