"""The command line end to end, as a user runs it (a subprocess with the bpy module)."""

import csv
import json

import bpy
import numpy as np
import pytest
from addon_helpers import ext, make_part
from cli_runner import PRESET, run_cli
from mesh_files import write_obj, write_stl

core = ext("core")


@pytest.fixture(scope="module")
def small_part():
    return core.hinge_plate(spacing=4.0)


@pytest.fixture(scope="module")
def stl_run(tmp_path_factory, small_part):
    tmp = tmp_path_factory.mktemp("cli")
    write_stl(tmp / "plate.stl", small_part.vertices, small_part.faces)
    out = run_cli("run", PRESET, "--mesh", "plate.stl", "--out", "res", "--samples", "600", "--variants", "5",
                  "--no-render", cwd=tmp)
    return tmp, out


def test_end_to_end_without_render_and_consistent_outputs(stl_run, small_part):
    tmp, out = stl_run
    assert out.returncode == 0, out.stdout + out.stderr
    res = tmp / "res"
    assert sorted(p.name for p in res.iterdir()) == [".pse_variation.json", "blender.log", "radii.csv", "report.html",
                                                      "study.blend", "study.npz", "summary.json"]
    b = core.load_study(res)
    # STL stores triangles: Blender merges their corners (in its own order); same points, own coordinates
    key = lambda v: v[np.lexsort(np.round(v, 3).T[::-1])]  # noqa: E731
    assert len(b.vertices) == len(small_part.vertices)
    np.testing.assert_allclose(key(b.vertices), key(small_part.vertices), atol=1e-3)
    with open(res / "radii.csv") as fh:
        radii_csv = [float(r["radius_mm"]) for r in csv.DictReader(fh)]
    np.testing.assert_allclose(radii_csv, b.radii, atol=1e-6)
    summary = json.loads((res / "summary.json").read_text())
    assert summary["yield"]["value"] == pytest.approx(np.mean(b.rho <= 1.0))
    assert summary["settings"]["Q"] == 600 and b.displacements.shape[0] == 5
    assert "Part-level yield" in (res / "report.html").read_text()
    assert "part-level yield" in out.stdout and "monte carlo" in out.stdout     # progress per phase
    bpy.ops.wm.open_mainfile(filepath=str(res / "study.blend"))
    obj = bpy.data.objects["plate"]
    keys = [k.name for k in obj.data.shape_keys.key_blocks if k.name.startswith("PSE_")]
    assert keys == [f"PSE_{i:04d}" for i in range(1, 6)]
    assert bpy.context.scene.frame_start == 1 and bpy.context.scene.frame_end == 5
    assert bpy.context.scene.frame_current == 1                     # it opens on variant 1


def test_metres_file_gives_the_same_radii_in_mm(stl_run, small_part):
    tmp, first = stl_run
    write_stl(tmp / "plate_m.stl", small_part.vertices / 1000.0, small_part.faces)
    out = run_cli("run", PRESET, "--mesh", "plate_m.stl", "--unit", "m", "--out", "res_m", "--samples", "600",
                  "--variants", "5", "--no-render", cwd=tmp)
    assert out.returncode == 0, out.stdout + out.stderr
    np.testing.assert_allclose(core.load_study(tmp / "res_m").radii, core.load_study(tmp / "res").radii, rtol=1e-4)


def test_obj_and_blend_object_inputs(tmp_path, small_part, scene):
    write_obj(tmp_path / "plate.obj", small_part.vertices, small_part.faces)
    out = run_cli("run", PRESET, "--mesh", "plate.obj", "--out", "res_obj", "--samples", "300", "--variants", "2",
                  "--no-render", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    b = core.load_study(tmp_path / "res_obj")
    np.testing.assert_allclose(b.vertices, small_part.vertices, atol=1e-4)     # no axis conversion
    obj = make_part(scene, small_part, name="plate_in_blend", mm_per_unit=1.0)
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "parts.blend"))
    out = run_cli("run", PRESET, "--mesh", "parts.blend:plate_in_blend", "--out", "res_blend", "--samples", "300",
                  "--variants", "2", "--no-render", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    np.testing.assert_allclose(core.load_study(tmp_path / "res_blend").radii, b.radii, rtol=1e-4)
    assert obj.name == "plate_in_blend"


def test_rendering_two_frames(tmp_path):
    out = run_cli("run", PRESET, "--out", "res", "--samples", "300", "--variants", "12", "--frames", "2",
                  cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    res = tmp_path / "res"
    frames = sorted((res / "turntable").glob("frame_*.png"))
    assert [f.name for f in frames] == ["frame_0001.png", "frame_0002.png"]
    assert (res / "turntable.mp4").stat().st_size > 1000
    for name in ("contact_sheet.png", "risk_map.png"):
        assert (res / name).stat().st_size > 10_000
    html = (res / "report.html").read_text()
    assert html.count("data:image/png;base64,") >= 4          # turntable, histogram, risk map, contact sheet
    assert "P<sub>000</sub>" in html and "η table" in html
    a = bpy.data.images.load(str(frames[0]))
    assert tuple(a.size) == (640, 480)
    px = np.empty(640 * 480 * 4, dtype=np.float32)
    a.pixels.foreach_get(px)
    assert px.reshape(-1, 4)[:, :3].std() > 0.02              # not a blank image


@pytest.mark.parametrize("args,message", [
    (["run"], "the following arguments are required: preset"),
    (["run", PRESET, "--bogus"], "unrecognized arguments: --bogus"),
    (["run", PRESET, "--samples", "many"], "invalid int value"),
    (["run", "missing.toml"], "preset not found"),
    (["run", PRESET, "--mesh", "nowhere.stl"], "mesh file not found"),
    (["run", PRESET, "--mesh", "notes.txt"], "unknown mesh format"),
    (["run", PRESET, "--mesh", "garbage.stl"], "garbage.stl"),
    (["run", "bad_key.toml"], "unknown key 'samplez'"),
    (["run", PRESET, "--samples", "-4"], "sampling.samples must be >= 1"),
])
def test_bad_usage_and_bad_input_exit_2_with_a_message(tmp_path, args, message):
    (tmp_path / "notes.txt").write_text("not a mesh\n")
    (tmp_path / "garbage.stl").write_bytes(b"solid nothing here\nthis is not an stl\n")
    (tmp_path / "bad_key.toml").write_text("[sampling]\nsamplez = 10\n")
    out = run_cli(*args, "--out", "res", cwd=tmp_path) if args != ["run"] else run_cli(*args, cwd=tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert message in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "res").exists()


def test_failure_part_way_leaves_no_output_and_keeps_an_existing_one(tmp_path):
    frozen_all = tmp_path / "frozen.toml"
    frozen_all.write_text('[zones]\nfrozen = ["u=0", "u=1"]\n[sampling]\nsamples = 100\nvariants = 2\n')
    out = run_cli("run", frozen_all, "--out", "res", cwd=tmp_path)
    assert out.returncode == 2 and "all control points are frozen" in out.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["frozen.toml"]     # nothing half-written
    (tmp_path / "res").mkdir()
    (tmp_path / "res" / "keep.txt").write_text("earlier results")
    out = run_cli("run", frozen_all, "--out", "res", "--overwrite", cwd=tmp_path)
    assert out.returncode == 2
    assert (tmp_path / "res" / "keep.txt").read_text() == "earlier results"


def test_cycles_cpu_option_renders_the_heat_map(tmp_path):
    out = run_cli("run", PRESET, "--out", "res", "--samples", "200", "--variants", "2", "--frames", "1",
                  "--engine", "cycles", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    img = bpy.data.images.load(str(tmp_path / "res" / "turntable" / "frame_0001.png"))
    px = np.empty(img.size[0] * img.size[1] * 4, dtype=np.float32)
    img.pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    assert rgb.std() > 0.02 and 0.05 < rgb.mean() < 0.95          # lit, neither black nor blown out
