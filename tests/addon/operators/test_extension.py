"""The extension in real Blender: operators, timeline, lattice, heat maps, units, persistence."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, evaluated, ext, make_part, snapshot

core = ext("core")
names = ext("pse_addon.names")
colormaps = ext("pse_addon.scene.colormaps")


def study_of(obj):
    return ext("pse_addon.scene.store").load_results(obj)


def engine_view(obj, geometry):
    """What the engine sees for this part: its envelope, weights and normals (mm)."""
    res = study_of(obj)
    env = res["envelope"]
    V = geometry.vertices
    return res, env, env.weights(V), core.vertex_normals(V, geometry.faces)


def test_manifest_passes_blenders_validator():
    tool = Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core/bl_pkg/cli/blender_ext.py"
    out = subprocess.run([sys.executable, str(tool), "validate", str(ROOT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_each_operator_on_the_demo_part(part, demo_geometry):
    assert bpy.ops.pse.envelope_create() == {"FINISHED"}
    lat = bpy.data.objects[names.lattice_name(part.name)]
    assert lat.parent == part and (lat.data.points_u, lat.data.points_v, lat.data.points_w) == (2, 3, 4)
    assert lat.data.interpolation_type_u == "KEY_LINEAR"

    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    zones = bpy.data.objects[names.zones_name(part.name)]
    assert zones.parent == part
    groups = [g.name for g in part.vertex_groups if g.name.startswith("PSE_P")]
    assert len(groups) == 24
    # radii equal the engine's on the same geometry
    expected = core.solve_radii(core.Envelope.around(demo_geometry.vertices, (2, 3, 4), padding=0.02),
                                demo_geometry.vertices,
                                core.vertex_normals(demo_geometry.vertices, demo_geometry.faces), 1.0,
                                max_radius=10.0)
    np.testing.assert_allclose(study_of(part)["radii"], expected.radii, rtol=1e-6)

    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    key = part.data.shape_keys
    assert [k.name for k in key.key_blocks] == ["Basis"] + [f"PSE_{i:04d}" for i in range(1, 7)]
    assert bpy.context.scene.frame_start == 1 and bpy.context.scene.frame_end == 6
    assert part.modifiers[-1].name == names.HEATMAP_MODIFIER
    assert part.pse.has_variants and part.pse.yield_value == 1.0
    lat = bpy.data.objects[names.lattice_name(part.name)]      # rebuilt by the study
    assert len(lat.data.shape_keys.key_blocks) == 7

    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    assert names.lattice_name(part.name) not in bpy.data.objects
    assert part.data.shape_keys is None
    assert not [a.name for a in part.data.attributes if a.name.startswith("PSE_")]
    assert not [g for g in part.vertex_groups if g.name.startswith("PSE_")]
    assert not part.modifiers


def test_frame_f_shows_exactly_variant_f_and_its_heat_map(part, demo_geometry):
    bpy.ops.pse.variants_generate()
    part.pse.exaggeration = 1.0                 # the true shapes (the display scale is tested in test_display)
    res, env, W, N = engine_view(part, demo_geometry)
    lim = core.Tolerance.symmetric(1.0).resolve(len(N))
    for f in (1, 4, 6):
        dP = res["displacements"][f - 1]
        expected = env.deform(demo_geometry.vertices, dP, weights=W)
        co, col = evaluated(part, f)
        np.testing.assert_allclose(co, expected, atol=2e-4)          # mm scene, float32
        d = np.einsum("vc,vc->v", expected - demo_geometry.vertices, N)
        ratio = d / lim.t
        np.testing.assert_allclose(col, colormaps.deviation_colors(ratio), atol=2e-3)
    # the variants differ from each other, and the heat map follows
    a, ca = evaluated(part, 2)
    b, cb = evaluated(part, 3)
    assert np.abs(a - b).max() > 1e-3 and np.abs(ca - cb).max() > 1e-3


def test_lattice_keys_are_the_displaced_control_points(part, demo_geometry):
    bpy.ops.pse.variants_generate()
    res, env, W, N = engine_view(part, demo_geometry)
    lat = bpy.data.objects[names.lattice_name(part.name)]
    order = ext("pse_addon.scene.lattice").blender_order(env.counts)
    M = np.array(lat.matrix_basis)
    for f in (1, 5):
        kb = lat.data.shape_keys.key_blocks[f"PSE_{f:04d}"]
        co = np.empty(len(kb.data) * 3, dtype=np.float32)
        kb.data.foreach_get("co", co)
        local = co.reshape(-1, 3)
        world = local @ M[:3, :3].T + M[:3, 3]          # part object space, mm (1 unit = 1 mm)
        expected = env.control_points(res["displacements"][f - 1])[order]
        np.testing.assert_allclose(world, expected, atol=1e-4)


def test_metres_and_millimetres_give_the_same_radii_in_mm(scene, demo_geometry):
    mm_part = make_part(scene, demo_geometry, "in_mm", mm_per_unit=1.0)
    bpy.ops.pse.zones_compute()
    r_mm = study_of(mm_part)["radii"]
    m_part = make_part(scene, demo_geometry, "in_m", mm_per_unit=1000.0)
    assert bpy.context.scene.unit_settings.scale_length == 1.0
    np.testing.assert_allclose(np.ptp(np.array([v.co for v in m_part.data.vertices[:50]]), axis=0).max() < 1, True)
    bpy.ops.pse.zones_compute()
    np.testing.assert_allclose(study_of(m_part)["radii"], r_mm, rtol=1e-5)


def test_transform_and_modifier_use_the_evaluated_mesh_in_object_space(scene, demo_geometry):
    obj = make_part(scene, demo_geometry, "moved")
    obj.location = (100.0, -40.0, 7.0)
    obj.rotation_euler = (0.3, -0.2, 1.1)
    obj.scale = (2.0, 2.0, 2.0)
    mod = obj.modifiers.new("lift", "DISPLACE")
    mod.strength = 3.0
    mod.direction = "Z"
    bpy.ops.pse.zones_compute()
    lifted = demo_geometry.vertices + [0.0, 0.0, 3.0 * (1 - 0.5)]   # displace with no texture: (1 - midlevel)
    env = core.Envelope.around(lifted, (2, 3, 4), padding=0.02)
    expected = core.solve_radii(env, lifted, core.vertex_normals(lifted, demo_geometry.faces), 1.0, max_radius=10.0)
    res = study_of(obj)
    np.testing.assert_allclose(res["radii"], expected.radii, rtol=1e-5)
    np.testing.assert_allclose(res["envelope"].origin, env.origin, atol=1e-4)
    sub = obj.modifiers.new("smooth", "SUBSURF")
    with pytest.raises(RuntimeError, match="change its vertex count"):
        bpy.ops.pse.zones_compute()
    obj.modifiers.remove(sub)


def test_rerunning_is_idempotent(part):
    bpy.ops.pse.variants_generate()
    first = snapshot()
    bpy.ops.pse.variants_generate()
    bpy.ops.pse.zones_compute()
    bpy.ops.pse.variants_generate()
    assert snapshot() == first


def test_influence_vertex_groups_hold_the_weights(part, demo_geometry):
    bpy.ops.pse.zones_compute()
    res, env, W, N = engine_view(part, demo_geometry)
    J = env.index(1, 2, 3)
    vg = part.vertex_groups["PSE_P1_2_3"]
    probe = np.arange(0, len(demo_geometry.vertices), 97)
    got = []
    for i in probe.tolist():          # a probe of a few vertices, for the check only
        try:
            got.append(vg.weight(i))
        except RuntimeError:
            got.append(0.0)
    np.testing.assert_allclose(got, W[probe, J], atol=6e-4)


def test_freeze_points_in_edit_mode(part):
    bpy.ops.pse.envelope_create()
    lat = bpy.data.objects[names.lattice_name(part.name)]
    bpy.context.view_layer.objects.active = lat
    sel = np.zeros(24, dtype=bool)
    sel[:6] = True                      # lattice order: u fastest -> w = 0 layer
    lat.data.points.foreach_set("select", sel)
    bpy.ops.object.mode_set(mode="EDIT")
    assert bpy.ops.pse.points_freeze() == {"FINISHED"}
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.objects.active = part
    bpy.ops.pse.zones_compute()
    res = study_of(part)
    frozen = res["frozen"].reshape(2, 3, 4)
    assert frozen[:, :, 0].all() and frozen.sum() == 6
    np.testing.assert_array_equal(res["radii"][res["frozen"]], 0.0)
    # unfreeze two of them again (the study rebuilt the lattice)
    lat = bpy.data.objects[names.lattice_name(part.name)]
    bpy.context.view_layer.objects.active = lat
    sel[:] = False
    sel[:2] = True
    lat.data.points.foreach_set("select", sel)
    bpy.ops.object.mode_set(mode="EDIT")
    bpy.ops.pse.points_unfreeze()
    bpy.ops.object.mode_set(mode="OBJECT")
    cs = ext("pse_addon.properties.config_store")
    assert int(cs.frozen_mask(part).sum()) == 4


def test_presets_apply_and_save(part, tmp_path):
    presets = ext("pse_addon.properties.presets")
    shipped = {name: path for name, path, user in presets.list_presets() if not user}
    assert {"hinge_plate_six_sigma", "local_flange", "statistical_six_sigma"} <= set(shipped)
    assert bpy.ops.pse.preset_apply(filepath=str(shipped["statistical_six_sigma"])) == {"FINISHED"}
    assert part.pse.mode == "statistical" and part.pse.use_target_yield
    assert part.pse.target_yield == pytest.approx(0.9973)
    bpy.ops.pse.preset_apply(filepath=str(shipped["local_flange"]))
    store = ext("pse_addon.properties.config_store")
    assert int(store.frozen_mask(part).sum()) == 18
    assert store.get(part, "zones", "frozen") == ["w=0", "w=1", "w=2"]   # rows kept as given
    assert store.get(part, "envelope", "knots") == [[], [], [0.25, 0.6]]
    assert store.config_of(part).envelope.degree == [1, 2, 2]
    part.pse.limit = 0.7
    assert bpy.ops.pse.preset_save(name="my flange") == {"FINISHED"}
    mine = {name: path for name, path, user in presets.list_presets() if user}
    assert "my_flange" in mine
    # the menu draws with Blender's preset machinery over these folders (shipped first, then the user's)
    folders = [Path(p).resolve() for p in presets.search_paths()]
    assert folders[0] == presets.SHIPPED.resolve() and mine["my_flange"].parent.resolve() in folders
    cfg = core.StudyConfig.from_toml(mine["my_flange"])
    assert cfg.tolerance.limit == 0.7 and cfg.zones.frozen == ["w=0", "w=1", "w=2"]      # exact, rows as given
    assert cfg.envelope.knots == [[], [], [0.25, 0.6]] and cfg.envelope.basis == "bspline"
    with pytest.raises(RuntimeError, match="exists"):
        bpy.ops.pse.preset_save(name="my flange")
    with pytest.raises(RuntimeError, match="unknown key"):
        bad = tmp_path / "bad.toml"
        bad.write_text("[zones]\nmood = 1\n")
        bpy.ops.pse.preset_apply(filepath=str(bad))


@pytest.mark.parametrize("case,match", [
    ("no_active", "no active object"),
    ("camera", "not a mesh"),
    ("empty_mesh", "empty"),
    ("zero_tolerance", "tolerance.limit must be > 0"),
    ("all_frozen", "all control points are frozen"),
])
def test_bad_input_gets_a_clear_report_and_leaves_the_scene_as_it_was(part, case, match):
    bpy.ops.pse.variants_generate()      # an earlier study that must survive
    if case == "no_active":
        bpy.context.view_layer.objects.active = None
    elif case == "camera":
        cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
        bpy.context.scene.collection.objects.link(cam)
        bpy.context.view_layer.objects.active = cam
    elif case == "empty_mesh":
        empty = bpy.data.objects.new("empty_part", bpy.data.meshes.new("empty_part"))
        bpy.context.scene.collection.objects.link(empty)
        bpy.context.view_layer.objects.active = empty
    elif case == "zero_tolerance":
        part.pse.limit = 0.0
    elif case == "all_frozen":
        ext("pse_addon.properties.config_store").put(part, "zones", "frozen", ["u=0", "u=1"])
    before = snapshot()
    for op in (bpy.ops.pse.variants_generate, bpy.ops.pse.zones_compute):
        if case in ("no_active", "camera"):
            assert not op.poll()
            with pytest.raises(RuntimeError):
                op()
            # the operator itself, bypassing poll, says why
            with pytest.raises(ValueError, match=match):
                ext("pse_addon.active").required_part(bpy.context)
        else:
            with pytest.raises(RuntimeError, match=match):
                op()
    assert snapshot() == before


def test_saved_file_reopens_and_plays_without_the_extension(part, demo_geometry, tmp_path):
    bpy.ops.pse.variants_generate()
    part.pse.exaggeration = 1.0
    res, env, W, N = engine_view(part, demo_geometry)
    expect = {f: env.deform(demo_geometry.vertices, res["displacements"][f - 1], weights=W) for f in (2, 5)}
    cols = {f: evaluated(part, f)[1] for f in (2, 5)}
    blend = tmp_path / "study.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    np.savez(tmp_path / "expect.npz", **{f"co{f}": v for f, v in expect.items()},
             **{f"col{f}": v for f, v in cols.items()})
    script = textwrap.dedent(f"""
        import os, tempfile, json
        os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()   # no extension installed here
        import bpy, numpy as np
        bpy.ops.wm.open_mainfile(filepath={str(blend)!r})
        assert not hasattr(bpy.types.Object, "pse")
        obj = bpy.data.objects["hinge"]
        e = np.load({str(tmp_path / "expect.npz")!r})
        out = {{"keys": len(obj.data.shape_keys.key_blocks), "stored": "pse_results" in obj.keys()}}
        for f in (2, 5):
            bpy.context.scene.frame_set(f)
            dg = bpy.context.evaluated_depsgraph_get()
            ev = obj.evaluated_get(dg)
            me = ev.to_mesh()
            co = np.empty(len(me.vertices) * 3, np.float32); me.vertices.foreach_get("co", co)
            col = np.empty(len(me.vertices) * 4, np.float32)
            me.attributes["PSE_deviation"].data.foreach_get("color", col)
            out[f"co{{f}}"] = float(np.abs(co.reshape(-1, 3) - e[f"co{{f}}"]).max())
            out[f"col{{f}}"] = float(np.abs(col.reshape(-1, 4) - e[f"col{{f}}"]).max())
            ev.to_mesh_clear()
        print("RESULT" + json.dumps(out))
    """)
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, run.stdout + run.stderr
    out = json.loads(line[0][6:])
    assert out["keys"] == 7 and out["stored"]
    for f in (2, 5):
        assert out[f"co{f}"] < 2e-4
        assert out[f"col{f}"] < 1e-5


def test_variants_written_a_few_at_a_time_are_the_same_shapes(part, demo_geometry, monkeypatch):
    """With a tiny chunk budget each variant's offsets are computed alone (as at a million vertices)."""
    monkeypatch.setattr(core.runtime.budget, "CHUNK_BYTES", 1)
    assert [(s.start, s.stop) for s in core.runtime.budget.variant_chunks(1000, 3, per_vertex=3)] == [(0, 1), (1, 2), (2, 3)]
    bpy.ops.pse.variants_generate()
    part.pse.exaggeration = 1.0
    res, env, W, N = engine_view(part, demo_geometry)
    for f in (1, 4, 6):
        expected = env.deform(demo_geometry.vertices, res["displacements"][f - 1], weights=W)
        np.testing.assert_allclose(evaluated(part, f)[0], expected, atol=2e-4)


def test_variant_ratios_in_chunks_equal_the_whole_computation(demo_geometry, monkeypatch):
    runner, heatmap = ext("pse_addon.runner"), ext("pse_addon.scene.heatmap")
    cfg = core.StudyConfig.from_toml(ROOT / "presets" / "hinge_plate_gap.toml", samples=300, variants=7)
    res = core.run_study(cfg, demo_geometry.vertices, demo_geometry.faces, demo_geometry.groups)
    assert res.reference.mode == "locators"
    d = res.reference.deviations(res.weights, res.normals, res.vertices, res.displacements)
    lim = res.limits
    whole = heatmap.deviation_ratio(d, lim.lower, lim.upper, lim.required)
    monkeypatch.setattr(core.runtime.budget, "CHUNK_BYTES", 8 * len(res.vertices) * 3)     # 3 variants a chunk
    ratios, biggest = runner.variant_ratios(res.reference.deviations, res.weights, res)
    assert ratios.dtype == np.float32 and ratios.shape == whole.shape
    np.testing.assert_allclose(ratios, whole, rtol=1e-6, atol=1e-7)
    assert biggest == pytest.approx(np.abs(d).max(), rel=1e-12)
    first, same = runner.variant_ratios(res.reference.deviations, res.weights, res, every=False)
    assert first.shape == (len(res.vertices), 1) and same == biggest
    np.testing.assert_array_equal(first[:, 0], ratios[:, 0])


def test_influence_groups_skipped_above_the_size_unless_asked_for(part, demo_geometry, monkeypatch):
    runner = ext("pse_addon.runner")
    bpy.ops.pse.zones_compute()
    assert "PSE_P1_2_3" in part.vertex_groups                          # the demo part: written
    monkeypatch.setattr(runner, "INFLUENCE_GROUPS_MAX_WEIGHTS", 1000)   # this part is now "large"
    bpy.ops.pse.zones_compute()
    assert not [g for g in part.vertex_groups if g.name.startswith("PSE_P")]   # ours, of the last study: gone
    notes = []
    assert runner.influence_groups_wanted(part, (len(demo_geometry.vertices), 24), notes) is False
    assert len(notes) == 1 and "influence vertex groups not written" in notes[0]
    part.pse.influence_groups = True                                   # the user asks for them
    notes = []
    assert runner.influence_groups_wanted(part, (len(demo_geometry.vertices), 24), notes) is True and not notes
    bpy.ops.pse.zones_compute()
    assert "PSE_P1_2_3" in part.vertex_groups
    part.pse.influence_groups = False
    assert runner.influence_groups_wanted(part, (10, 2), []) is False
