"""Framing of the turntable: the part spans at least 60 % of the image width in
every frame and stays inside it, at the resolution asked for — measured on the rendered pixels."""

import os
import subprocess
import sys

import bpy
import numpy as np
from addon_helpers import ROOT, ext

legend = ext("pse_addon.scene.legend")

CLI = ROOT / "pse_addon" / "cli.py"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"


def test_every_turntable_frame_frames_the_part(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    out = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", "res", "--samples", "100",
                          "--variants", "2", "--frames", "8", "--resolution", "320x200"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    frames = sorted((tmp_path / "res" / "turntable").glob("frame_*.png"))
    assert len(frames) == 8
    for path in frames:
        img = bpy.data.images.load(str(path))
        assert tuple(img.size) == (320, 200)
        px = np.empty(320 * 200 * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        rgb = px.reshape(200, 320, 4)[:, :, :3]
        rgb = rgb[::-1]                                                   # row 0 at the top
        background = np.median(rgb[:, :3, :].reshape(-1, 3), axis=0)      # the left columns are background
        # The part lies clear of the legend's bands (top: variant and exaggeration, right: colour bar).
        top = int(np.ceil(legend.BAND_TOP * 320))
        right = 320 - int(np.ceil(legend.BAND_RIGHT * 320))
        part = np.abs(rgb[top:, :right] - background).max(axis=2) > 0.04
        cols = np.flatnonzero(part.any(axis=0))
        rows = np.flatnonzero(part.any(axis=1))
        assert (cols.max() - cols.min() + 1) / 320 >= 0.6, path.name
        assert cols.min() > 0 and cols.max() < right - 1, path.name
        assert rows.min() > 0 and rows.max() < 200 - top - 1, path.name
        bpy.data.images.remove(img)
    bad = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", "res2", "--resolution", "wide"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and "--resolution must be WIDTHxHEIGHT" in bad.stderr
