"""One study configuration, lossless: a preset that uses every key of
the schema runs identically from the command line, from the panel (Apply Preset,
then Generate) and from `python -m core run`; summary.json records exactly what
ran; the panel keeps and saves every key; the engine's validation applies in the
operators, with the scene left as it was."""

import json
import os
import subprocess
import sys
import tomllib

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, ext, snapshot

core = ext("core")
cs = ext("pse_addon.properties.config_store")
EVERY_KEY = ROOT / "tests" / "addon" / "support" / "data" / "every_key.toml"
CLI = ROOT / "pse_addon" / "cli.py"


def _env():
    return {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}


@pytest.fixture(scope="module")
def three_runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lossless")
    cli = subprocess.run([sys.executable, str(CLI), "run", str(EVERY_KEY), "--out", "cli", "--no-render"],
                         cwd=tmp, env=_env(), capture_output=True, text=True, timeout=600)
    assert cli.returncode == 0, cli.stdout + cli.stderr
    engine = subprocess.run([sys.executable, "-m", "core", "run", str(EVERY_KEY), "--out", str(tmp / "engine")],
                            cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=600)
    assert engine.returncode == 0, engine.stdout + engine.stderr
    return core.load_study(tmp / "cli"), core.load_study(tmp / "engine"), tmp


def every_key_dict():
    return core.StudyConfig.from_toml(EVERY_KEY).to_dict()


def test_the_preset_uses_every_key_of_the_schema():
    data = tomllib.loads(EVERY_KEY.read_text())
    cfg = core.StudyConfig()
    for section in ("envelope", "tolerance", "zones", "sampling", "reference", "material", "fixture", "compute"):
        # tolerance.limit / profile are the alternatives to the lower / upper used here; sampling.model
        # belongs to method = "learned" (a preset of its own: tests/addon/jobs/test_learn.py); compute.scheduler
        # to a Dask cluster (tests/addon/jobs/test_scheduler_cli.py).
        schema = set(cfg.to_dict()[section]) - {"tolerance": {"limit", "profile"}, "sampling": {"model"},
                                                 "compute": {"scheduler"}}.get(section, set())
        assert set(data[section]) == schema, section
    assert set(data) == set(cfg.to_dict())
    kinds = {k for reg in data["tolerance"]["regions"] for k in reg} - {"group"}
    assert kinds == {"lower", "upper", "profile", "limit"}
    assert {k for m in data["measures"] for k in m} == set(core.study.checks.MEASURE_KEYS)
    assert {k for loc in data["reference"]["locators"] for k in loc} == set(core.study.checks.LOCATOR_KEYS)
    assert {k for p in data["fixture"]["points"] for k in p} == set(core.study.checks.FIXTURE_KEYS)


def test_summary_records_exactly_what_ran(three_runs):
    cli, engine, _ = three_runs
    assert cli.summary["settings"]["config"] == every_key_dict()
    assert engine.summary["settings"]["config"] == every_key_dict()
    lim = cli.arrays
    flange = core.hinge_plate().groups["flange"] & ~core.hinge_plate().groups["hole_rims"]
    np.testing.assert_array_equal(lim["tol_lower"][flange], -0.2)     # the region's own lower / upper
    np.testing.assert_array_equal(lim["tol_upper"][flange], 0.3)


def test_command_line_panel_and_engine_give_identical_radii_and_variants(three_runs, scene):
    cli, engine, _ = three_runs
    np.testing.assert_array_equal(cli.radii, engine.radii)
    np.testing.assert_array_equal(cli.displacements, engine.displacements)
    np.testing.assert_array_equal(cli.rho, engine.rho)
    # the panel: the built-in part as a mesh object, Apply Preset, Generate Variants
    scene.unit_settings.scale_length = 0.001
    geo = core.hinge_plate()
    part = ext("pse_addon.scene.mesh").create_part_object(geo.name, geo.vertices, geo.faces, scene, geo.groups)
    bpy.context.view_layer.objects.active = part
    assert bpy.ops.pse.preset_apply(filepath=str(EVERY_KEY)) == {"FINISHED"}
    assert cs.raw(part) == every_key_dict()
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    stored = ext("pse_addon.scene.store").load_results(part)
    np.testing.assert_array_equal(stored["radii"], engine.radii)
    np.testing.assert_array_equal(stored["displacements"], engine.displacements)
    assert stored["summary"]["settings"]["config"] == every_key_dict()


def test_the_panel_keeps_what_it_has_no_widget_for_and_saves_it_unchanged(part):
    assert bpy.ops.pse.preset_apply(filepath=str(EVERY_KEY)) == {"FINISHED"}
    s = part.pse
    # the widgets show the preset (float32 views), the stored configuration is exact
    assert s.tolerance_kind == "LOWER_UPPER" and s.basis == "nurbs" and s.sampling == "sobol"
    assert tuple(s.counts) == (4, 3, 3) and s.degree_custom and tuple(s.degree) == (2, 2, 2)
    assert [r.kind for r in s.regions] == ["LOWER_UPPER", "PROFILE", "LIMIT", "EXCLUDE"]
    assert s.regions[0].lower == pytest.approx(-0.2) and s.regions[0].upper == pytest.approx(0.3)
    shown = {(sec, key) for sec, key, _ in cs.describe_no_widget(cs.raw(part))}
    assert shown == {("envelope", "knots"), ("envelope", "weights"), ("zones", "sample_points"),
                     ("sampling", "distribution"), ("sampling", "truncate"), ("sampling", "chunk")}
    # editing a widget changes that value only, to the decimal typed
    s.target_yield = 0.99
    assert cs.get(part, "sampling", "target_yield") == 0.99
    s.regions[1].profile = 0.7
    assert cs.raw(part)["tolerance"]["regions"][1] == {"group": "bead", "profile": 0.7}
    expected = every_key_dict()
    expected["sampling"]["target_yield"] = 0.99
    expected["tolerance"]["regions"][1]["profile"] = 0.7
    assert cs.raw(part) == expected
    assert bpy.ops.pse.preset_save(name="all of it") == {"FINISHED"}
    saved = {n: p for n, p, user in ext("pse_addon.properties.presets").list_presets() if user}["all_of_it"]
    again = core.StudyConfig.from_toml(saved).to_dict()
    expected["name"] = "all_of_it"
    assert again == expected


@pytest.mark.parametrize("section,key,value,match", [
    ("envelope", "weights", [1.0, 2.0], "NURBS weights must have shape"),
    ("envelope", "degree", [3, 3, 3], "knots must hold 0 interior knots"),
    ("envelope", "knots", [[1.2], [], []], "interior knots must lie strictly inside"),
    ("zones", "frozen", [3], "frozen entry 3 must be a point"),
    ("sampling", "target_yield", 1.0, "target_yield must lie strictly between 0 and 1"),
])
def test_operators_apply_the_engines_validation_and_leave_the_scene(part, section, key, value, match):
    assert bpy.ops.pse.preset_apply(filepath=str(EVERY_KEY)) == {"FINISHED"}
    part.pse.samples = 300
    bpy.ops.pse.variants_generate()                  # an earlier study that must survive
    cs.put(part, section, key, value)
    before = snapshot()
    for op in (bpy.ops.pse.variants_generate, bpy.ops.pse.zones_compute, bpy.ops.pse.envelope_create):
        with pytest.raises(RuntimeError, match=match):
            op()
    assert snapshot() == before
    assert cs.get(part, section, key) == value       # the user's entry is kept, not "corrected"


def test_float_widgets_give_back_the_decimal_typed(part):
    for value in (0.7, 0.3, 1.1, 0.0254):
        part.pse.limit = value
        assert cs.get(part, "tolerance", "limit") == value
    part.pse.counts = (30, 30, 30)                   # no silent clamping: the engine decides
    assert cs.get(part, "envelope", "counts") == [30, 30, 30]
    with pytest.raises(RuntimeError, match="too large to run by default"):
        bpy.ops.pse.zones_compute()


def test_a_study_blend_from_the_command_line_plays_in_a_plain_blender_of_that_version(three_runs):
    """The file opens in the Blender that wrote it (4.2 LTS when this suite runs on 4.2) without the
    extension, and frame f shows variant f."""
    cli, _, tmp = three_runs
    script = f"""
import json, os, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp()
import bpy, numpy as np
bpy.ops.wm.open_mainfile(filepath={str(tmp / 'cli' / 'study.blend')!r})
obj = bpy.data.objects["hinge_plate"]
out = {{"addon": hasattr(bpy.types.Object, "pse"), "version": list(bpy.app.version)}}
for f in (1, 3):
    bpy.context.scene.frame_set(f)
    e = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = e.to_mesh(); co = np.empty(len(me.vertices) * 3, np.float32); me.vertices.foreach_get("co", co)
    out[str(f)] = co[:3000].tolist(); e.to_mesh_clear()
print("RESULT" + json.dumps(out))
"""
    run = subprocess.run([sys.executable, "-c", script], env=_env(), capture_output=True, text=True, timeout=300)
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, run.stdout[-2000:] + run.stderr[-2000:]
    got = json.loads(line[0][6:])
    assert not got["addon"] and got["version"] == list(bpy.app.version)
    env = cli.envelope
    V = cli.vertices[:1000]
    F = cli.summary["display"]["exaggeration"]              # shown: nominal + F (variant - nominal)
    for f in (1, 3):
        expected = V + F * (env.deform(V, cli.displacements[f - 1]) - V)
        np.testing.assert_allclose(np.reshape(got[str(f)], (-1, 3)), expected, atol=2e-4 * max(F, 1))
