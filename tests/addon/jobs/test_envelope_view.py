"""The envelope view (paper Figs. 6 and 8): envelope.png (the part in its control
net, a sphere per control point sized and coloured by its radius) and envelope_variant.png (a
variant's net displaced beside the nominal net) in every rendered run and in the report; the nets
follow the frame in a plain Blender; hidden in the turntable unless --show-envelope."""

import base64
import os
import subprocess
import sys

import bpy
import numpy as np
from addon_helpers import ROOT, ext

CLI = ROOT / "pse_addon" / "cli.py"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"
bridge_net = ext("pse_addon.scene.net")
colormaps = ext("pse_addon.scene.colormaps")
store = ext("pse_addon.scene.store")
heatmap = ext("pse_addon.scene.heatmap")


def _run(tmp_path, out, *args):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    res = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", out, "--samples", "300",
                          "--variants", "4", "--frames", "2", *args], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    return tmp_path / out


def _rgb(path):
    img = bpy.data.images.load(str(path))
    w, h = img.size
    px = np.empty(w * h * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[:, :, :3]


def _yellow(rgb):
    """Share of yellow pixels (the largest radius' colour, shaded) left of the legend's colour bar."""
    legend = ext("pse_addon.scene.legend")
    rgb = rgb[:, : int(rgb.shape[1] * (1 - legend.BAND_RIGHT))]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return float(np.mean((r > 0.5) & (g > 0.45) & (b < 0.6 * g)))


def _orange(rgb):
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return float(np.mean((r > 0.6) & (g > 0.2) & (g < 0.6) & (b < 0.2)))


def test_envelope_images_in_every_run_and_the_report(tmp_path):
    res = _run(tmp_path, "plain")
    env_png, var_png = res / "envelope.png", res / "envelope_variant.png"
    assert env_png.is_file() and var_png.is_file()
    report = (res / "report.html").read_text()
    for path in (env_png, var_png):
        assert base64.b64encode(path.read_bytes()).decode() in report       # embedded, not linked
    # envelope.png: spheres coloured by radius (the largest radius' colour is there), no displaced net;
    # envelope_variant.png: the orange displaced net.
    assert _yellow(_rgb(env_png)) > 0.002
    assert _orange(_rgb(env_png)) < 5e-5
    assert _orange(_rgb(var_png)) > 0.002
    # The turntable hides the nets unless asked for.
    frame = res / "turntable" / "frame_0001.png"
    assert _orange(_rgb(frame)) < 5e-5
    shown = _run(tmp_path, "shown", "--show-envelope")
    assert _orange(_rgb(shown / "turntable" / "frame_0001.png")) > 5e-4


def _evaluated_points(obj):
    e = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = e.to_mesh()
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    e.to_mesh_clear()
    return co.reshape(-1, 3)


def test_the_displaced_net_follows_the_frame_exaggerated_like_the_part(part, scene):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    part.pse.exaggeration = 8.0
    nets = bridge_net.find_nets(part)
    assert len(nets) == 2 and all(o.hide_render for o in nets)            # hidden by default
    bridge_net.set_visible(part, True)
    res = store.load_results(part)
    P = res["envelope"].control_points()                                  # mm = scene units here
    nominal, displaced = (bpy.data.objects[bridge_net.net_name(part.name, d)] for d in (False, True))
    for f in (1, 3):
        scene.frame_set(f)
        expected = {"nominal": P, "displaced": P + 8.0 * res["displacements"][f - 1]}
        for name, obj in (("nominal", nominal), ("displaced", displaced)):
            got = _evaluated_points(obj)
            gap = np.sqrt(((expected[name][:, None, :] - got[None, :, :]) ** 2).sum(-1)).min(axis=1)
            assert gap.max() < 1e-3, (name, f, gap.max())
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert not bridge_net.find_nets(part)
