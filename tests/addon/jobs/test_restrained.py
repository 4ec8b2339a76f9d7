"""The restrained state in Blender and on the command line, with CalculiX itself."""

import json
import os
import subprocess
import sys

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, evaluated, ext

core = ext("core")
names = ext("pse_addon.names")
colormaps = ext("pse_addon.scene.colormaps")
PRESET = ROOT / "presets" / "hinge_plate_restrained.toml"
CLI = ROOT / "pse_addon" / "cli.py"


@pytest.fixture(scope="module")
def ccx():
    try:
        return core.reference.calculix.find_ccx()
    except core.reference.calculix.CalculixError as exc:
        if os.environ.get("CI"):
            pytest.fail(str(exc))
        pytest.skip(str(exc))


def test_the_timeline_plays_the_restrained_or_the_free_shapes(part, demo_geometry, ccx, monkeypatch):
    assert bpy.ops.pse.preset_apply(filepath=str(PRESET)) == {"FINISHED"}
    part.pse.samples, part.pse.variants = 300, 3
    # Two variants' fields at a time: the restrained keys come in two chunks (1-2, 3), as at a million vertices.
    monkeypatch.setattr(core.runtime.budget, "CHUNK_BYTES", 8 * len(part.data.vertices) * 3 * 2)
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    part.pse.exaggeration = 1.0
    keys = [k.name for k in part.data.shape_keys.key_blocks]
    assert [k for k in keys if k.startswith("PSE_R_")] == ["PSE_R_0001", "PSE_R_0002", "PSE_R_0003"]
    res = ext("pse_addon.scene.store").load_results(part)
    env = res["envelope"]
    V = demo_geometry.vertices
    W = env.weights(V)
    N = core.vertex_normals(V, demo_geometry.faces)
    cfg = core.StudyConfig.from_toml(PRESET)
    fixture = core.reference.calculix.resolve_fixture(cfg.fixture.points, V, N, demo_geometry.groups)
    S, _ = core.reference.calculix.influence_coefficients(V, demo_geometry.faces, core.reference.calculix.Material(1.2), fixture, ccx=ccx)
    ref = core.reference.datums.restrained(env, fixture, S, N)
    held = ref.restrained_displacements(W, res["displacements"])
    assert part.pse.timeline_state == "RESTRAINED"
    for f in (1, 2, 3):
        co, col = evaluated(part, f)
        np.testing.assert_allclose(co, V + held[f - 1], atol=2e-4)
        d = np.einsum("vc,vc->v", held[f - 1], N)
        np.testing.assert_allclose(col, colormaps.deviation_colors(d / 1.0), atol=2e-3)
    part.pse.timeline_state = "FREE"
    for f in (2,):
        co, col = evaluated(part, f)
        free = env.deform(V, res["displacements"][f - 1], weights=W)
        np.testing.assert_allclose(co, free, atol=2e-4)
        d = np.einsum("vc,vc->v", free - V, N)
        np.testing.assert_allclose(col, colormaps.deviation_colors(d / 1.0), atol=2e-3)
    summary = res["summary"]
    assert summary["free_state"] and summary["restrained_state"]["yield"] == summary["yield"]["value"]
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert part.data.shape_keys is None


@pytest.mark.main_blender_only        # CalculiX and the command line (the Blender side is tested on every version)
def test_the_command_line_keeps_the_deck_and_reports_both_states(tmp_path, ccx):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    out = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", "res", "--samples", "300",
                          "--variants", "2", "--no-render", "--ccx", ccx], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=900)
    assert out.returncode == 0, out.stdout + out.stderr
    res = tmp_path / "res"
    deck = (res / "ccx" / "fixture.inp").read_text()
    assert deck.count("*STEP") == 12 and "*SHELL SECTION" in deck and "1.2" in deck
    assert (res / "ccx" / "fixture.log").exists()
    s = json.loads((res / "summary.json").read_text())
    assert s["reference"]["mode"] == "restrained" and s["free_state"]["yield"] <= s["restrained_state"]["yield"]
    assert "Free and restrained" in (res / "report.html").read_text()
    b = core.load_study(res)
    assert b.arrays["fixture_sensitivity"].shape[0] == 12 and b.arrays["variant_restrained"].shape[0] == 2
    # Outside run too the study is measured restrained: the csv carries the restrained shape and
    # deviation, and operations record the restrained reference.
    ex = subprocess.run([sys.executable, str(CLI), "export", "res", "--format", "csv", "--out", "csv"],
                        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert ex.returncode == 0, ex.stdout + ex.stderr
    W = b.envelope.weights(b.vertices, outside="clamp")
    for q in (1, 2):
        rows = np.loadtxt(tmp_path / "csv" / f"variant_{q:04d}.csv", delimiter=",", skiprows=1)
        np.testing.assert_allclose(rows[:, 7], b.arrays["variant_restrained"][q - 1], atol=1e-8)
        free = np.einsum("vc,vc->v", np.asarray(W @ b.displacements[q - 1]), b.normals)
        assert np.max(np.abs(rows[:, 7] - free)) > 1e-3                   # not the free deviation
        moved = b.reference(W).restrained_displacements(W, b.displacements[q - 1][None])[0]
        np.testing.assert_allclose(rows[:, 4:7], moved, atol=1e-8)          # the restrained shape
    op = subprocess.run([sys.executable, str(CLI), "operations", "res", "--pattern", "bend", "--count", "3"],
                        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert op.returncode == 0, op.stdout + op.stderr
    assert json.loads((res / "operations_bend" / "operations.json").read_text())["reference"] == "restrained"
    # CalculiX missing: a clear error naming where to get it, nothing written
    bad = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", "res2", "--samples", "100",
                          "--variants", "1", "--no-render", "--ccx", str(tmp_path / "nowhere" / "ccx")],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert bad.returncode == 2 and "apt-get install calculix-ccx" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "res2").exists()


def test_a_deck_gives_its_material_and_keeps_its_quads_for_calculix(tmp_path, ccx):
    """An Abaqus deck of S4 and S3 shells with its own *SHELL SECTION / *ELASTIC: the restrained study
    uses them (the preset gives no [material]) and CalculiX gets the same quads and triangles."""
    nx, ny = 12, 8
    xs, ys = np.linspace(0, 60, nx + 1), np.linspace(0, 40, ny + 1)
    nodes = [(x, y) for x in xs for y in ys]
    nid = lambda i, j: i * (ny + 1) + j + 1                    # noqa: E731
    quads, tris = [], []
    for i in range(nx):
        for j in range(ny):
            a, b, c, d = nid(i, j), nid(i + 1, j), nid(i + 1, j + 1), nid(i, j + 1)
            if j == 0:
                tris += [(a, b, c), (a, c, d)]
            else:
                quads.append((a, b, c, d))
    lines = ["*NODE"] + [f"{k + 1}, {x:.4f}, {y:.4f}, 0.0" for k, (x, y) in enumerate(nodes)]
    lines += ["*ELEMENT, TYPE=S4, ELSET=P"] + [f"{e + 1}, " + ", ".join(map(str, q)) for e, q in enumerate(quads)]
    lines += ["*ELEMENT, TYPE=S3, ELSET=P"] + [f"{len(quads) + e + 1}, " + ", ".join(map(str, t))
                                              for e, t in enumerate(tris)]
    lines += ["*SHELL SECTION, ELSET=P, MATERIAL=AL", "2.0", "*MATERIAL, NAME=AL", "*ELASTIC", "70000.0, 0.33"]
    (tmp_path / "panel.inp").write_text("\n".join(lines) + "\n")
    fixture = [{"point": [5.0, 5.0, 0.0], "direction": "z"}, {"point": [55.0, 5.0, 0.0], "direction": "z"},
               {"point": [30.0, 35.0, 0.0], "direction": "z"}, {"point": [10.0, 0.0, 0.0], "direction": "y"},
               {"point": [50.0, 0.0, 0.0], "direction": "y"}, {"point": [0.0, 20.0, 0.0], "direction": "x"}]
    points = ",\n".join("  { point = %s, direction = \"%s\" }" % (f["point"], f["direction"]) for f in fixture)
    (tmp_path / "held.toml").write_text(f'[reference]\nmode = "restrained"\n[fixture]\npoints = [\n{points}\n]\n'
                                        "[sampling]\nsamples = 200\nvariants = 2\n")
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    out = subprocess.run([sys.executable, str(CLI), "run", "held.toml", "--mesh", "panel.inp", "--out", "res",
                          "--no-render"], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    s = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert s["material"] == {"thickness": 2.0, "E": 70000.0, "nu": 0.33}
    deck = (tmp_path / "res" / "ccx" / "fixture.inp").read_text()
    body = deck.split("*ELEMENT, TYPE=S4, ELSET=PART")[1]
    s4 = body.split("*ELEMENT, TYPE=S3, ELSET=PART")[0].strip().splitlines()
    s3 = body.split("*ELEMENT, TYPE=S3, ELSET=PART")[1].split("*MATERIAL")[0].strip().splitlines()
    assert len(s4) == len(quads) and len(s3) == len(tris)
