"""Deviation references and measures in Blender: labelled markers, the
panel's lists, and a heat map and rho that follow the reference."""

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, evaluated, ext
from mathutils import Vector

core = ext("core")
cs = ext("pse_addon.properties.config_store")
names = ext("pse_addon.names")
colormaps = ext("pse_addon.scene.colormaps")
GAP = ROOT / "presets" / "hinge_plate_gap.toml"


def markers(part):
    return {o.name: o for o in ext("pse_addon.scene.markers").find_markers(part)}


def test_locators_and_measures_are_labelled_markers_along_their_directions(part):
    assert bpy.ops.pse.preset_apply(filepath=str(GAP)) == {"FINISHED"}
    part.pse.samples, part.pse.variants = 300, 3
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    found = markers(part)
    assert set(found) == {names.marker_name(part.name, "LOCATOR", n) for n in ("A1", "A2", "A3", "B1", "B2", "C1")} | \
        {names.marker_name(part.name, "MEASURE", n) for n in ("bead_top", "flange_corner", "gap_door_inner")}
    res = ext("pse_addon.scene.store").load_results(part)["summary"]
    for loc in res["reference"]["locators"]:
        obj = found[names.marker_name(part.name, "LOCATOR", loc["name"])]
        assert obj.empty_display_type == "CONE" and obj.show_name and obj.parent == part
        np.testing.assert_allclose(obj.matrix_world.translation, loc["point"], atol=1e-4)
        axis = obj.matrix_world.to_3x3() @ Vector((0, 1, 0))          # a cone points along local +Y
        np.testing.assert_allclose(np.array(axis.normalized()), loc["direction"], atol=1e-6)
    gap = found[names.marker_name(part.name, "MEASURE", "gap_door_inner")]
    assert gap.empty_display_type == "SINGLE_ARROW"
    np.testing.assert_allclose(np.array((gap.matrix_world.to_3x3() @ Vector((0, 0, 1))).normalized()),
                               [0, 1, 0], atol=1e-6)
    assert res["measures"]["gap_door_inner"]["nominal"] == pytest.approx(2.0, abs=1e-6)
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert not markers(part)


def test_the_panel_edits_the_reference_locators_and_measures(part):
    s = part.pse
    assert s.reference_mode == "nominal" and len(s.measures) == 0
    assert bpy.ops.pse.list_item_add(which="MEASURE") == {"FINISHED"}
    m = s.measures[0]
    m.label = "flange_tip"
    m.point = (150.0, 90.0, 22.0)
    m.direction_kind = "y"
    m.lsl, m.usl = -0.6, 0.8
    assert cs.raw(part)["measures"] == [{"name": "flange_tip", "point": [150.0, 90.0, 22.0], "direction": "y",
                                         "lsl": -0.6, "usl": 0.8}]
    m.source = "GROUP"
    m.group = "flange"
    m.direction_kind = "VECTOR"
    m.direction = (0.0, 0.6, 0.8)
    assert cs.raw(part)["measures"][0] == {"name": "flange_tip", "group": "flange", "direction": [0.0, 0.6, 0.8],
                                           "lsl": -0.6, "usl": 0.8}
    s.reference_mode = "locators"
    for _ in range(6):
        bpy.ops.pse.list_item_add(which="LOCATOR")
    with pytest.raises(RuntimeError, match="leaves a rigid motion free"):      # six copies of one locator
        bpy.ops.pse.zones_compute()
    presets = core.StudyConfig.from_toml(GAP).to_dict()["reference"]["locators"]
    for loc, spec in zip(s.locators, presets):
        loc.label = spec["name"]
        loc.point = spec["point"]
        loc.direction_kind = spec["direction"]
    assert cs.raw(part)["reference"]["locators"] == presets
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    bpy.ops.pse.list_item_remove(which="LOCATOR", index=5)
    assert len(s.locators) == 5 and len(cs.raw(part)["reference"]["locators"]) == 5


def test_heat_map_and_rho_follow_the_reference(part, demo_geometry):
    assert bpy.ops.pse.preset_apply(filepath=str(GAP)) == {"FINISHED"}
    part.pse.reference_mode = "best_fit"
    part.pse.samples, part.pse.variants = 400, 4
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    res = ext("pse_addon.scene.store").load_results(part)
    env = res["envelope"]
    V = demo_geometry.vertices
    N = core.vertex_normals(V, demo_geometry.faces)
    W = env.weights(V)
    ref = core.reference.datums.best_fit(W, N, V, np.ones(len(V), bool))
    for f in (1, 3):
        d = ref.deviations(W, N, V, res["displacements"][f - 1][None])[:, 0]
        _, col = evaluated(part, f)
        np.testing.assert_allclose(col, colormaps.deviation_colors(d / 1.0), atol=2e-3)
        nominal = np.einsum("vc,vc->v", W @ res["displacements"][f - 1], N)
        assert np.abs(d - nominal).max() > 1e-3                 # the rigid part was removed
    # rho of the analysed variants is the best-fit one
    rho_kept = np.abs(ref.deviations(W, N, V, res["displacements"])).max(axis=0)
    np.testing.assert_allclose(res["rho"][:4], rho_kept, rtol=1e-5)


def test_a_gap_to_a_mating_object_of_the_file(part):
    mate = core.geometry.parts.hinge_mate()
    ext("pse_addon.scene.mesh").create_part_object("door_inner", mate.vertices, mate.faces, bpy.context.scene)
    bpy.context.view_layer.objects.active = part
    assert bpy.ops.pse.preset_apply(filepath=str(GAP)) == {"FINISHED"}
    part.pse.measures[2].mate = "door_inner"
    part.pse.samples, part.pse.variants = 200, 2
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    gap = ext("pse_addon.scene.store").load_results(part)["summary"]["measures"]["gap_door_inner"]
    assert gap["mate"] == "door_inner" and gap["nominal"] == pytest.approx(2.0, abs=1e-4)


def test_a_gap_to_a_mating_file_beside_the_preset(tmp_path):
    import json
    import os
    import subprocess
    import sys
    mate = core.geometry.parts.hinge_mate()
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in mate.vertices]
    lines += ["f " + " ".join(str(i + 1) for i in q) for q in mate.faces]
    (tmp_path / "door_inner.obj").write_text("\n".join(lines) + "\n")
    text = GAP.read_text().replace('mate = "builtin:hinge_mate"', 'mate = "door_inner.obj"')
    (tmp_path / "gap.toml").write_text(text)
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    out = subprocess.run([sys.executable, str(ROOT / "pse_addon" / "cli.py"), "run", str(tmp_path / "gap.toml"),
                          "--out", "res", "--samples", "200", "--variants", "2", "--no-render"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    gap = json.loads((tmp_path / "res" / "summary.json").read_text())["measures"]["gap_door_inner"]
    assert gap["mate"] == "door_inner.obj" and gap["nominal"] == pytest.approx(2.0, abs=1e-4)
    assert "gap_door_inner" in (tmp_path / "res" / "measures.csv").read_text()
