"""``make docs`` writes docs/sidebar.md from the panels drawn on the demo part: the tool runs."""

import os
import subprocess
import sys

import pytest
from addon_helpers import ROOT


@pytest.mark.main_blender_only          # a documentation tool, run with the main Blender
def test_the_sidebar_outline_is_drawn_on_the_demo_part(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    out = subprocess.run([sys.executable, str(ROOT / "tools" / "sidebar_outline.py"), str(tmp_path / "s.md")],
                         env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    text = (tmp_path / "s.md").read_text()
    assert "hinge_plate: 26352 vertices" in text and "26,352 vertices" in text
    for panel in ("▾ Part & Tolerance", "▾ Reference & Measures", "▾ Envelope", "▾ Zones", "▾ Variants"):
        assert panel in text, panel
    assert " 0 ppm out" not in text and "ppm (95 %)" in text
