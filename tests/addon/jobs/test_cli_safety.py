"""The command line never loses or silently changes what the user had:
output folders, bad input, interrupts, temporary files, units, T-joint decks.
Each case runs the real command line (a subprocess with the bpy module) with its
own temporary directory, which must be empty afterwards."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from addon_helpers import ROOT, ext
from cli_runner import run_private
from mesh_files import write_gltf, write_obj, write_stl

core = ext("core")
CLI = ROOT / "pse_addon" / "cli.py"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"
QUICK = ["--samples", "200", "--variants", "2", "--no-render"]


cli = run_private


def listing(folder):
    return sorted(p.name for p in folder.iterdir())


def assert_clean_error(out, code, message):
    assert out.returncode == code, out.stdout + out.stderr
    assert message in out.stderr, out.stderr
    assert "Traceback" not in out.stderr + out.stdout


def test_out_holding_other_files_or_an_existing_file_is_refused_and_untouched(work):
    run, tmp = work
    (run / "mine").mkdir()
    (run / "mine" / "thesis.docx").write_text("years of work")
    (run / "notes.txt").write_text("a file")
    for target, message in (("mine", "folder of other files"), ("notes.txt", "is an existing file"),
                            (".", "is the current folder"), ("..", "a folder above the current folder"),
                            (str(run.parent), "a folder above the current folder"),
                            ("/", "the root folder"), ("~", "your home folder")):
        for extra in ([], ["--overwrite"]):
            out = cli("run", PRESET, "--out", target, *QUICK, *extra, cwd=run, tmpdir=tmp)
            assert_clean_error(out, 2, message)
    assert listing(run) == ["mine", "notes.txt"]
    assert (run / "mine" / "thesis.docx").read_text() == "years of work"
    assert (run / "notes.txt").read_text() == "a file"


def test_an_earlier_study_is_replaced_only_with_overwrite_and_a_users_file_blocks_it(work):
    run, tmp = work
    assert cli("run", PRESET, "--out", "res", *QUICK, cwd=run, tmpdir=tmp).returncode == 0
    first = (run / "res" / "study.npz").read_bytes()
    out = cli("run", PRESET, "--out", "res", *QUICK, "--seed", "5", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "add --overwrite")
    assert (run / "res" / "study.npz").read_bytes() == first
    out = cli("run", PRESET, "--out", "res", *QUICK, "--seed", "5", "--overwrite", cwd=run, tmpdir=tmp)
    assert out.returncode == 0, out.stderr
    assert (run / "res" / "study.npz").read_bytes() != first
    assert listing(run) == ["res"]                               # no staging or old copy left beside it
    (run / "res" / "my_notes.txt").write_text("mine")
    out = cli("run", PRESET, "--out", "res", *QUICK, "--overwrite", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "files this tool did not write (my_notes.txt)")
    assert (run / "res" / "my_notes.txt").read_text() == "mine"
    # an empty folder the user made is fine
    (run / "empty").mkdir()
    assert cli("run", PRESET, "--out", "empty", *QUICK, cwd=run, tmpdir=tmp).returncode == 0
    assert "study.npz" in listing(run / "empty")


def test_no_subcommand_writes_over_the_study_or_files_it_reads(work):
    run, tmp = work
    assert cli("run", PRESET, "--out", "res", *QUICK, cwd=run, tmpdir=tmp).returncode == 0
    out = cli("export", "res", "--format", "obj", "--out", "obj", cwd=run, tmpdir=tmp)
    assert out.returncode == 0, out.stderr
    study = {p.name: p.read_bytes() for p in (run / "res").iterdir()}
    exported = {p.name: p.read_bytes() for p in (run / "obj").iterdir()}
    for args in (["export", "res", "--format", "stl", "--out", "res"],
                 ["fit", "res", "--measured", "obj/variant_0001.obj", "--out", "res"],
                 ["fit", "res", "--measured", "obj/variant_0001.obj", "--out", "obj"],
                 ["operations", "res", "--pattern", "bend", "--out", "res"],
                 ["learn", "res", "--measured", "obj", "--out", "obj"]):
        out = cli(*args, "--overwrite", cwd=run, tmpdir=tmp)
        assert_clean_error(out, 2, "never writes over what it reads")
    assert {p.name: p.read_bytes() for p in (run / "res").iterdir()} == study
    (run / "res" / "p.toml").write_bytes(PRESET.read_bytes())          # a preset kept in the study
    out = cli("run", "res/p.toml", "--out", "res", *QUICK, "--overwrite", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "holds the input res/p.toml")
    (run / "res" / "p.toml").unlink()
    assert {p.name: p.read_bytes() for p in (run / "res").iterdir()} == study
    assert {p.name: p.read_bytes() for p in (run / "obj").iterdir()} == exported
    assert listing(run) == ["obj", "res"]


@pytest.mark.parametrize("case,message", [
    ("frozen_int", "frozen entry 3 must be a point [i, j, k]"),
    ("preset_folder", "is a folder, not a TOML file"),
    ("unwritable", "cannot write --out /proc/pse_results"),
    ("bad_weights", "NURBS weights must have shape (24,)"),
    ("bad_degree", "degree 4 is not valid for 2 control points"),
    ("bad_knots", "interior knots must lie strictly inside (0, 1)"),
    ("region_signs", "need lower < 0 < upper"),
    ("too_large", "too large to run by default"),
])
def test_bad_input_is_exit_2_with_a_message_and_nothing_written(work, case, message):
    run, tmp = work
    presets = {
        "frozen_int": "[zones]\nfrozen = [3]\n",
        "bad_weights": '[envelope]\nbasis = "nurbs"\nweights = [1.0, 2.0]\n',
        "bad_degree": '[envelope]\nbasis = "bspline"\ndegree = 4\n',
        "bad_knots": '[envelope]\ncounts = [4, 3, 3]\nbasis = "bspline"\ndegree = [2, 2, 2]\n'
                     'knots = [[1.5], [], []]\n',
        "region_signs": '[tolerance]\nregions = [{ group = "flange", lower = 0.2, upper = 0.3 }]\n',
        "too_large": "[envelope]\ncounts = [30, 30, 30]\n",
    }
    preset = PRESET
    out_dir = "res"
    if case in presets:
        preset = run / "p.toml"
        preset.write_text(presets[case])
    elif case == "preset_folder":
        preset = run / "a_folder"
        preset.mkdir()
    elif case == "unwritable":
        out_dir = "/proc/pse_results"
    t0 = time.perf_counter()
    out = cli("run", preset, "--out", out_dir, *QUICK, cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, message)
    assert not (run / "res").exists()
    if case == "too_large":
        assert "27000 control points" in out.stderr and "GB" in out.stderr and "--allow-large" in out.stderr
        assert time.perf_counter() - t0 < 120                # refused before the weights are built


def _wait_for(path, text, timeout=120):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if path.exists() and text in path.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"'{text}' never appeared: {path.read_text() if path.exists() else ''}")


@pytest.mark.parametrize("sig,code,phase", [
    (signal.SIGINT, 130, "monte carlo"), (signal.SIGTERM, 143, "monte carlo"),
    (signal.SIGTERM, 143, "turntable 0/"), (signal.SIGINT, 130, "PSE Variation: preset"),
    (signal.SIGHUP, 129, "monte carlo"),                # a closed terminal
    (signal.SIGTERM, 143, "while Blender starts"), (signal.SIGINT, 130, "while Blender starts")])
def test_interrupts_leave_no_output_no_staging_and_no_temporary_files(work, sig, code, phase):
    run, tmp = work
    env = {k: v for k, v in os.environ.items() if k not in ("BLENDER_USER_RESOURCES", "TMPDIR")}
    env["TMPDIR"] = str(tmp)
    samples = "300" if "turntable" in phase else "400000"
    log, err = run / "stdout.txt", run / "stderr.txt"
    with open(log, "w") as fo, open(err, "w") as fe:
        proc = subprocess.Popen([sys.executable, str(CLI), "run", str(PRESET), "--out", "res", "--samples",
                                 samples, "--variants", "3", "--frames", "36"],
                                cwd=run, env=env, stdout=fo, stderr=fe, text=True)
        try:
            if phase == "while Blender starts":
                time.sleep(0.6)                        # past Python's start, inside Blender's
            else:
                _wait_for(log, phase)
            proc.send_signal(sig)
            assert proc.wait(timeout=300) == code, log.read_text() + err.read_text()
        finally:
            if proc.poll() is None:
                proc.kill()
    text = err.read_text()
    assert "Traceback" not in text and "interrupted" in text, text
    assert listing(run) == ["stderr.txt", "stdout.txt"]        # no --out, no staging folder


def test_non_finite_coordinates_in_the_file_are_refused_naming_the_first(work):
    run, tmp = work
    part = core.hinge_plate(spacing=8.0)
    V = part.vertices.copy()
    V[7, 2] = np.nan
    V[11, 0] = np.inf
    write_obj(run / "nan.obj", V, part.faces)
    with np.errstate(invalid="ignore"):
        write_stl(run / "inf.stl", V, part.faces)
    ply = ["ply", "format ascii 1.0", f"element vertex {len(V)}", "property float x", "property float y",
           "property float z", f"element face {len(part.faces)}", "property list uchar int vertex_indices",
           "end_header"] + [f"{x} {y} {z}" for x, y, z in V] + [f"3 {a} {b} {c}" for a, b, c in part.faces]
    (run / "nan.ply").write_text("\n".join(ply) + "\n")
    for name, count, first in (("nan.obj", 2, "vertex 7"), ("nan.ply", 2, "vertex 7"), ("inf.stl", None, "corner")):
        out = cli("run", PRESET, "--mesh", name, "--out", "res", *QUICK, cwd=run, tmpdir=tmp)
        assert_clean_error(out, 2, f"{name}: ")
        assert "NaN or infinite" in out.stderr and first in out.stderr
        if count:
            assert f"{count} vertices" in out.stderr
    assert not (run / "res").exists()


def test_a_deck_with_a_bad_coordinate_names_the_node_by_its_id(work):
    """NaN, or a number beyond float32, on a deck's node: refused naming the deck's own node ID."""
    run, tmp = work
    rows = [(101, 0, 0, 0), (102, 10, 0, 0), (413, 10, 10, 0), (104, 0, 10, 0)]
    for value, problem in (("nan", "NaN or infinite"), ("1e39", "coordinates beyond 3.4e+38")):
        deck = ["*NODE"] + [f"{n}, {x}, {y}, {value if n == 413 else z}" for n, x, y, z in rows]
        deck += ["*ELEMENT, TYPE=S4R, ELSET=PLATE", "1, 101, 102, 413, 104"]
        (run / "bad.inp").write_text("\n".join(deck) + "\n")
        out = cli("run", PRESET, "--mesh", "bad.inp", "--out", "res", *QUICK, cwd=run, tmpdir=tmp)
        assert_clean_error(out, 2, f"bad.inp: 1 node has {problem}")
        assert "the first is node 413 on line 4" in out.stderr and not (run / "res").exists()


def test_a_part_in_metres_read_as_mm_runs_with_a_warning_naming_size_and_unit(work):
    run, tmp = work
    part = core.hinge_plate(spacing=6.0)
    write_stl(run / "plate_m.stl", part.vertices / 1000.0, part.faces)
    out = cli("run", PRESET, "--mesh", "plate_m.stl", "--out", "res", *QUICK, cwd=run, tmpdir=tmp)
    assert out.returncode == 0, out.stderr
    assert "warning: the part's largest side is 0.15 mm as read" in out.stdout and "--unit" in out.stdout
    summary = json.loads((run / "res" / "summary.json").read_text())
    assert any("implausible" in m for m in summary["messages"])
    out = cli("run", PRESET, "--mesh", "plate_m.stl", "--unit", "m", "--out", "res_m", *QUICK, cwd=run, tmpdir=tmp)
    assert out.returncode == 0 and "implausible" not in out.stdout


def test_jobs_too_large_are_refused_with_their_estimate_before_any_work(work):
    run, tmp = work
    assert cli("run", PRESET, "--out", "res", *QUICK, cwd=run, tmpdir=tmp).returncode == 0
    t0 = time.perf_counter()
    out = cli("operations", "res", "--pattern", "bend", "--count", "100000", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "operations --count 100000 on")
    assert "GB" in out.stderr and "--allow-large" in out.stderr
    out = cli("sweep", PRESET, "--max-count", "40", "--out", "sw", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "this sweep is too large to run by default")
    assert "64000 control points" in out.stderr and "--allow-large" in out.stderr
    out = cli("run", PRESET, "--out", "big", "--samples", "1000000000", "--no-render", cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "too large to run by default (a Monte Carlo of more than 10 min)")
    assert "1e+09 samples: about" in out.stderr and "--allow-large" in out.stderr
    assert time.perf_counter() - t0 < 120                           # refused at once, not after the work
    assert listing(run) == ["res"]


def test_a_refused_run_writes_nothing_under_home(work, tmp_path):
    """Neither Blender's thumbnail folders nor matplotlib's caches appear for a run that is refused."""
    run, tmp = work
    home = tmp_path / "home"
    home.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("BLENDER_USER_RESOURCES", "XDG_CACHE_HOME",
                                                             "MPLCONFIGDIR")}
    out = subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--out", "x", "--samples", "0"], cwd=run,
                         env=dict(env, HOME=str(home), TMPDIR=str(tmp)), capture_output=True, text=True, timeout=300)
    assert_clean_error(out, 2, "sampling.samples must be >= 1")
    assert sorted(str(p.relative_to(home)) for p in home.rglob("*")) == []


@pytest.mark.skipif(os.geteuid() != 0 if hasattr(os, "geteuid") else True, reason="mounting a small tmpfs needs root")
def test_a_full_disk_is_a_plain_message_and_leaves_nothing(work, tmp_path):
    run, tmp = work
    small = tmp_path / "small"
    small.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3M", "tmpfs", str(small)]).returncode != 0:
        pytest.skip("this machine cannot mount a tmpfs")
    try:
        out = cli("run", PRESET, "--out", small / "res", *QUICK, cwd=run, tmpdir=tmp)
        assert out.returncode == 1 and "the disk is full" in out.stderr and "--out is as it was" in out.stderr
        assert "Traceback" not in out.stderr + out.stdout and "internal error" not in out.stderr
        assert listing(small) == []                                   # no staging folder, no partial study
    finally:
        subprocess.run(["umount", str(small)])


def test_an_empty_out_that_cannot_be_written_is_named_as_given(work):
    """An empty --out the user may not write to: refused before any work, naming --out (not a
    staging folder). Made unwritable with the immutable flag, which holds even for root."""
    run, tmp = work
    locked = run / "locked"
    locked.mkdir()
    if subprocess.run(["chattr", "+i", str(locked)], capture_output=True).returncode != 0:
        pytest.skip("this file system has no immutable flag (chattr)")
    try:
        out = cli("run", PRESET, "--out", "locked", *QUICK, cwd=run, tmpdir=tmp)
        assert_clean_error(out, 2, "cannot write --out locked: it is an empty folder you may not write to")
        assert ".pse_staging" not in out.stderr and listing(run) == ["locked"] and listing(locked) == []
    finally:
        subprocess.run(["chattr", "-i", str(locked)])


def test_a_gltf_part_is_read_in_metres_as_its_specification_says(work):
    """An 85 mm part in glTF (0.085 m in the file) is an 85 mm part, with no --unit."""
    run, tmp = work
    part = core.hinge_plate(spacing=6.0)
    write_gltf(run / "plate.gltf", part.vertices / 1000.0, part.faces)
    out = cli("run", PRESET, "--mesh", "plate.gltf", "--out", "res", *QUICK, cwd=run, tmpdir=tmp)
    assert out.returncode == 0, out.stderr
    size = json.loads((run / "res" / "summary.json").read_text())["part"]["size_mm"]
    np.testing.assert_allclose(sorted(size), sorted(np.ptp(part.vertices, axis=0)), rtol=1e-5)
    assert "implausible" not in out.stdout + out.stderr and "1 unit = 1000 mm" in out.stdout
    out = cli("run", PRESET, "--mesh", "plate.gltf", "--unit", "mm", "--out", "res_mm", *QUICK, cwd=run, tmpdir=tmp)
    assert out.returncode == 0 and "implausible" in out.stdout           # --unit still decides when given


def write_t_joint_deck(path):
    """An Abaqus deck of a web with a flange standing on an interior line (T-joint), S4 shells."""
    sys.path.insert(0, str(ROOT / "tests" / "engine"))
    from parts import t_joint_part
    V, F = t_joint_part()
    lines = ["*HEADING", "T-joint deck", "*NODE"]
    lines += [f"{i + 1}, {x:.6f}, {y:.6f}, {z:.6f}" for i, (x, y, z) in enumerate(V)]
    lines += ["*ELEMENT, TYPE=S4, ELSET=PLATE"]
    lines += [f"{e + 1}, " + ", ".join(str(n + 1) for n in q) for e, q in enumerate(F)]
    lines += ["*SHELL SECTION, ELSET=PLATE, MATERIAL=STEEL", "1.0", "*MATERIAL, NAME=STEEL",
              "*ELASTIC", "210000.0, 0.3"]
    path.write_text("\n".join(lines) + "\n")
    return V


def test_a_deck_with_t_joints_runs_and_says_so(work):
    run, tmp = work
    write_t_joint_deck(run / "tee.inp")
    out = cli("run", PRESET, "--mesh", "tee.inp", "--out", "res", *QUICK, cwd=run, tmpdir=tmp)
    assert out.returncode == 0, out.stdout + out.stderr
    summary = json.loads((run / "res" / "summary.json").read_text())
    assert summary["part"]["t_joint_edges"] == 6
    assert "6 edges are shared by three or more faces" in (run / "res" / "report.html").read_text()
    assert "6 edges are shared by three or more faces" in out.stdout


@pytest.mark.main_blender_only
def test_an_assembly_preset_refuses_a_parts_flags_and_its_own_bad_keys_writing_nothing(work):
    run, tmp = work
    preset = ROOT / "presets" / "hinge_on_panel.toml"
    out = cli("run", preset, "--out", "asm", "--mesh", "part.stl", *QUICK, cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "--mesh is a part's setting")
    (run / "bad.toml").write_text(preset.read_text().replace("max_snap = 6.0", "max_snap = 6.0\nsnap = 1"))
    out = cli("run", "bad.toml", "--out", "asm", *QUICK, cwd=run, tmpdir=tmp)
    assert_clean_error(out, 2, "unknown key 'snap' in [assembly]")
    assert listing(run) == ["bad.toml"]
