"""``cli.py fit`` with scans: point to surface by default, --register for a
misplaced scan, corresponding vertices for the part's own mesh; fit.json says the verdict, its
reason, the coverage, the matched points and the registration."""

import json

import numpy as np
import pytest
from addon_helpers import ext
from cli_runner import PRESET
from cli_runner import run_cli as cli

# The command line and the engine only: run on the main Blender (make test skips it on the LTS runs).
pytestmark = pytest.mark.main_blender_only

core = ext("core")


def test_fit_reports_coverage_registration_and_its_reason(tmp_path):
    assert cli("run", str(PRESET), "--out", "res", "--no-render", "--samples", "200", "--variants", "3",
               cwd=tmp_path).returncode == 0
    b = core.load_study(tmp_path / "res")
    W = b.envelope.weights(b.vertices)
    Y = b.vertices + W @ b.displacements[0]
    rng = np.random.default_rng(2)
    T = np.asarray(b.faces)[:, :3]
    t = rng.integers(len(T), size=20000)
    r1, r2 = rng.random(len(t)), rng.random(len(t))
    s = np.sqrt(r1)[:, None]
    scan = (1 - s) * Y[T[t, 0]] + s * (1 - r2[:, None]) * Y[T[t, 1]] + s * r2[:, None] * Y[T[t, 2]]
    c = scan.mean(axis=0)
    R = core.validation.scan_fit.rotation(np.radians([0.0, 0.3, 0.4]))                  # 0.5 deg
    np.savetxt(tmp_path / "placed.xyz", scan)
    np.savetxt(tmp_path / "misplaced.xyz", (scan - c) @ R.T + c + [0.6, 0.8, 0.0])
    out = cli("fit", "res", "--measured", "misplaced.xyz", "--register", "--out", "f1", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    f = json.loads((tmp_path / "f1" / "fit.json").read_text())
    assert f["mode"] == "scan" and f["verdict"] == "captured" and f["captured"], f["reason"]
    assert f["coverage"] > 0.95 and f["matched_points"] > 19000
    assert abs(f["registration"]["angle_deg"] - 0.5) < 0.06
    assert "captured:" in out.stdout and "registration: " in out.stdout
    half = scan[scan[:, 0] < np.median(scan[:, 0])]
    np.savetxt(tmp_path / "half.xyz", half[::2])
    out = cli("fit", "res", "--measured", "half.xyz", "--out", "f2", cwd=tmp_path)
    f = json.loads((tmp_path / "f2" / "fit.json").read_text())
    assert f["verdict"] == "captured" and 0.3 < f["coverage"] < 0.7 and f["registration"] is None
    assert "of the part the scan covers" in f["reason"]
    # The part's own mesh (an exported variant, the same faces): corresponding vertices.
    assert cli("export", "res", "--format", "obj", "--variants", "1", "--out", "obj", cwd=tmp_path).returncode == 0
    out = cli("fit", "res", "--measured", "obj/variant_0001.obj", "--out", "f3", cwd=tmp_path)
    f = json.loads((tmp_path / "f3" / "fit.json").read_text())
    assert out.returncode == 0 and f["mode"] == "vertices" and f["captured"] and f["residual_rms_mm"] < 0.01
    assert f["nearest_variant_key"] == "PSE_0001"
    out = cli("fit", "res", "--measured", "obj/variant_0001.obj", "--correspondence", "scan", "--out", "f4",
              cwd=tmp_path)
    assert json.loads((tmp_path / "f4" / "fit.json").read_text())["mode"] == "scan"
    bad = cli("fit", "res", "--measured", "half.xyz", "--correspondence", "vertices", "--out", "f5", cwd=tmp_path)
    assert bad.returncode == 2 and "corresponding vertices need" in bad.stderr and not (tmp_path / "f5").exists()
