"""Validation, operations, sweep and CAE decks in Blender and on the command line."""

import json

import bpy
import numpy as np
import pytest
from addon_helpers import evaluated, ext
from cli_runner import PRESET, run_cli
from mesh_files import bdf_deck
from parts import grid_sheet

core = ext("core")
names = ext("pse_addon.names")

INP = """*HEADING
plate
*NODE
1, 0.0, 0.0, 0.0
2, 10.0, 0.0, 0.0
3, 10.0, 10.0, 0.0
4, 0.0, 10.0, 0.0
5, 20.0, 0.0, 1.0
6, 20.0, 10.0, 1.0
7, 99.0, 99.0, 99.0
*ELEMENT, TYPE=S4R, ELSET=PLATE
1, 1, 2, 3, 4
*ELEMENT, TYPE=S3, ELSET=TRI
2, 2, 5, 6
3, 2, 6, 3
"""


def test_cae_decks_import_with_the_right_nodes_and_faces(tmp_path, scene):
    cae = ext("pse_addon.jobs.cae")
    (tmp_path / "plate.inp").write_text(INP)
    V, faces, notes = cae.read_deck(tmp_path / "plate.inp")
    assert len(V) == 6 and any("left out 1 node no element uses" in n for n in notes)     # node 7 belongs to no shell
    assert sorted(f.shape[1] for f in faces) == [3, 4] and sum(len(f) for f in faces) == 3
    Vg, quads, tris = grid_sheet()
    (tmp_path / "sheet.bdf").write_text(bdf_deck(Vg, quads, tris))
    V2, faces2, _ = cae.read_deck(tmp_path / "sheet.bdf")
    assert len(V2) == len(Vg)
    np.testing.assert_allclose(V2, Vg, atol=2e-3)                          # 8-character fields
    assert {f.shape[1]: len(f) for f in faces2} == {4: len(quads), 3: len(tris)}
    assert bpy.ops.pse.import_cae(filepath=str(tmp_path / "sheet.bdf"), unit="mm") == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.name == "sheet" and len(obj.data.vertices) == len(Vg) and len(obj.data.polygons) == len(quads) + len(tris)
    for bad, match in [("nowhere.inp", "not found"), ("plate.step", "unknown CAE deck")]:
        with pytest.raises(ValueError, match=match):
            cae.read_deck(tmp_path / bad)
    (tmp_path / "beams.inp").write_text("*NODE\n1, 0, 0, 0\n2, 1, 0, 0\n*ELEMENT, TYPE=B31\n1, 1, 2\n")
    with pytest.raises(ValueError, match="no shell elements"):
        cae.read_deck(tmp_path / "beams.inp")


def test_measured_fit_operator_gives_a_fit_key_and_residual_map(part):
    bpy.ops.pse.variants_generate()
    res = ext("pse_addon.scene.store").load_results(part)
    env = res["envelope"]
    geo = core.hinge_plate(spacing=3.0)
    W = env.weights(geo.vertices)
    target = res["displacements"][1]
    measured = ext("pse_addon.scene.mesh").create_part_object(
        "scan", geo.vertices + W @ target, geo.faces, bpy.context.scene)
    measured.location = (5.0, 0.0, 0.0)            # moved in the scene: fitting works in the part's coordinates
    part.location = (5.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    measured.select_set(True)
    part.select_set(True)
    bpy.context.view_layer.objects.active = part
    assert bpy.ops.pse.measured_fit() == {"FINISHED"}
    key = part.data.shape_keys.key_blocks[names.FIT_KEY]
    co = np.empty(len(key.data) * 3, dtype=np.float32)
    key.data.foreach_get("co", co)
    diff = np.linalg.norm(co.reshape(-1, 3) - (geo.vertices + W @ target), axis=1)
    assert np.sqrt(np.mean(diff**2)) < 5e-3 and diff.max() < 0.03      # the fitted shape is the measured one
    resid = ext("pse_addon.scene.mesh").get_float_attribute(part.data, names.FIT_RESIDUAL)
    assert resid is not None and np.sqrt(np.mean(resid**2)) < 5e-3
    bpy.ops.pse.results_clear()
    assert part.data.shape_keys is None and names.FIT_RESIDUAL not in part.data.attributes


def test_measured_fit_needs_zones_and_a_measured_mesh(part):
    other = ext("pse_addon.scene.mesh").create_part_object("other", core.hinge_plate(spacing=3.0).vertices,
                                                            core.hinge_plate(spacing=3.0).faces, bpy.context.scene)
    other.select_set(True)
    part.select_set(True)
    bpy.context.view_layer.objects.active = part
    with pytest.raises(RuntimeError, match="no zones yet"):
        bpy.ops.pse.measured_fit()


@pytest.mark.parametrize("kind", ["bend", "twist", "stretch", "punch"])
def test_operation_variants_operator_puts_conforming_variants_on_the_timeline(part, kind):
    bpy.ops.pse.zones_compute()
    assert bpy.ops.pse.operation_variants(pattern=kind, count=5) == {"FINISHED"}
    keys = [k.name for k in part.data.shape_keys.key_blocks if k.name.startswith("PSE_0")]
    assert keys == [f"PSE_{i:04d}" for i in range(1, 6)]
    geo = core.hinge_plate(spacing=3.0)
    N = core.vertex_normals(geo.vertices, geo.faces)
    worst = 0.0
    for f in (1, 3, 5):
        co, col = evaluated(part, f)
        d = np.einsum("vc,vc->v", co - geo.vertices, N)
        worst = max(worst, np.abs(d).max())
    assert worst <= 1.0 + 1e-3                       # inside the zones: within |d| <= 1 mm
    assert worst > 0.05                              # and the extremes really move
    co1, _ = evaluated(part, 1)
    co5, _ = evaluated(part, 5)
    np.testing.assert_allclose(co1 - geo.vertices, -(co5 - geo.vertices), atol=2e-4)   # -a and +a


def test_cli_fit_operations_sweep_and_a_deck(tmp_path):
    Vg, quads, tris = grid_sheet(n=16, size=80.0)
    (tmp_path / "sheet.bdf").write_text(bdf_deck(Vg, quads, tris))
    out = run_cli("run", PRESET, "--mesh", "sheet.bdf", "--out", "study", "--samples", "300", "--variants", "4",
                  "--no-render", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    b = core.load_study(tmp_path / "study")
    assert len(b.vertices) == len(Vg)
    W = b.envelope.weights(b.vertices)
    rng = np.random.default_rng(0)
    measured = b.vertices + W @ b.displacements[1] + rng.normal(scale=0.01, size=b.vertices.shape)
    np.savetxt(tmp_path / "measured.xyz", measured)
    out = run_cli("fit", "study", "--measured", "measured.xyz", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    fit = json.loads((tmp_path / "study" / "fit" / "fit.json").read_text())
    assert fit["captured"] and fit["residual_rms_mm"] < 0.03 and fit["nearest_variant_key"] == "PSE_0002"
    npz = np.load(tmp_path / "study" / "fit" / "fit.npz")
    assert npz["displacements"].shape == (b.radii.size, 3) and npz["residual"].shape == (len(Vg),)
    far = b.vertices + W @ (6.0 * b.displacements[1])
    np.savetxt(tmp_path / "far.xyz", far)
    out = run_cli("fit", "study", "--measured", "far.xyz", "--out", "fit_far", cwd=tmp_path)
    fit_far = json.loads((tmp_path / "fit_far" / "fit.json").read_text())
    assert out.returncode == 0 and not fit_far["captured"] and fit_far["violations"]
    np.savetxt(tmp_path / "metres.xyz", measured / 1000.0)
    out = run_cli("fit", "study", "--measured", "metres.xyz", "--out", "fit_m", cwd=tmp_path)
    assert out.returncode == 2 and "mismatched units" in out.stderr and not (tmp_path / "fit_m").exists()
    (tmp_path / "empty.xyz").write_text("")
    out = run_cli("fit", "study", "--measured", "empty.xyz", "--out", "fit_e", cwd=tmp_path)
    assert out.returncode == 2 and "empty" in out.stderr
    out = run_cli("operations", "study", "--pattern", "bend", "--count", "5", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    ops = json.loads((tmp_path / "study" / "operations_bend" / "operations.json").read_text())
    assert ops["all_conform"] and len(ops["rho"]) == 5 and max(ops["rho"]) > 0.3
    assert ops["scaled_to"] == "zones" and ops["limit_amplitude_mm"] > ops["zone_amplitude_mm"]
    out = run_cli("operations", "study", "--pattern", "twist", "--count", "5", "--to-limit", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    lim = json.loads((tmp_path / "study" / "operations_twist" / "operations.json").read_text())
    assert lim["scaled_to"] == "limit" and abs(max(lim["rho"]) - 1.0) < 1e-9
    assert lim["max_amplitude_mm"] == lim["limit_amplitude_mm"] > lim["zone_amplitude_mm"]
    assert lim["outside_zones_at_limit"] and "would not have generated" in lim["note"]
    assert "would not have generated" in out.stdout
    out = run_cli("sweep", PRESET, "--mesh", "sheet.bdf", "--max-count", "3", "--samples", "50", "--out", "sweep",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = json.loads((tmp_path / "sweep" / "sweep.json").read_text())
    # the study's 2 x 3 x 4 first, its five neighbours (no 1-point axis), then the default sweep
    assert [r["role"] for r in rows] == ["study"] + ["neighbour"] * 5 + ["sweep"] * 3
    assert [r["g"] for r in rows] == [24, 36, 16, 32, 18, 30, 8, 27, 27]
    assert "★" in (tmp_path / "sweep" / "sweep.html").read_text()
    assert "Resolution sweep" in (tmp_path / "sweep" / "sweep.html").read_text()
