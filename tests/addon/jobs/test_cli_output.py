"""A quiet command line: one line per phase, Blender's own log hidden unless
--verbose, --quiet for scripts; warnings and errors always shown."""

import os
import re
import subprocess
import sys

import pytest
from addon_helpers import ROOT

CLI = ROOT / "pse_addon" / "cli.py"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"


def cli(*args, cwd):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    return subprocess.run([sys.executable, str(CLI), "run", str(PRESET), "--samples", "200", "--variants", "12",
                           "--frames", "6", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=600)


def test_the_run_fits_one_screen_and_hides_blenders_log(tmp_path):
    out = cli("--out", "res", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    lines = out.stdout.splitlines()
    assert len(lines) < 40, out.stdout
    text = out.stdout + out.stderr
    for noise in ("Saved:", "EGL", "Fra:", "Info: Saved", "Video append"):
        assert noise not in text, noise
    kept = (tmp_path / "res" / "blender.log").read_text()           # ... but kept with the study
    assert "Saved:" in kept and "frame_0001.png" in kept
    for phase in ("zones", "monte carlo", "turntable", "report", "part-level yield", "wrote res/"):
        assert phase in out.stdout, phase
    # each phase's own time, and they add up to the run's
    timeline = next(ln for ln in lines if ln.startswith("  time: "))
    items, total = timeline[len("  time: "):].rsplit("; ", 1)
    own = {name: float(sec) for name, sec in re.findall(r"([a-z ]+) (\d+\.\d) s", items.replace(", ", ","))}
    assert {"part", "mesh", "zones", "monte carlo", "scene", "render", "report", "saving"} <= set(own), own
    assert sum(own.values()) == pytest.approx(float(total.split()[0]), abs=0.05 * len(own) + 0.05)
    wrote = next(ln for ln in lines if ln.startswith("wrote res/"))
    assert float(re.search(r" in (\d+\.\d) s", wrote)[1]) == pytest.approx(float(total.split()[0]), abs=0.15)


def test_verbose_shows_blenders_log_and_quiet_keeps_the_result_and_warnings(tmp_path):
    loud = cli("--out", "loud", "--verbose", cwd=tmp_path)
    assert loud.returncode == 0 and "Saved:" in loud.stdout + loud.stderr
    assert "Saved:" in (tmp_path / "loud" / "blender.log").read_text()    # printed live and kept
    # a part in metres read as mm: the warning stays even with --quiet
    sys.path.insert(0, str(ROOT / "tests" / "addon"))
    from addon_helpers import ext
    from mesh_files import write_stl
    part = ext("core").hinge_plate(spacing=8.0)
    write_stl(tmp_path / "m.stl", part.vertices / 1000.0, part.faces)
    quiet = cli("--mesh", "m.stl", "--out", "quiet", "--quiet", "--no-render", cwd=tmp_path)
    assert quiet.returncode == 0, quiet.stderr
    lines = quiet.stdout.splitlines()
    warned = next(i for i, ln in enumerate(lines) if ln.startswith("warning: the part's largest side"))
    assert warned < next(i for i, ln in enumerate(lines) if ln.startswith("part-level yield"))
    # where it arises, before the zones, in the normal output too
    normal = cli("--mesh", "m.stl", "--out", "normal", "--no-render", cwd=tmp_path).stdout.splitlines()
    assert next(i for i, ln in enumerate(normal) if ln.startswith("warning: the part's largest side")) \
        < next(i for i, ln in enumerate(normal) if ln.startswith("  zones"))
    assert any(ln.startswith("part-level yield") for ln in lines) and any(ln.startswith("wrote quiet/") for ln in lines)
    assert not any("monte carlo" in ln or ln.startswith("  ") for ln in lines)
    bad = cli("--out", "x", "--quiet", "--verbose", cwd=tmp_path)
    assert bad.returncode == 2 and "not allowed with argument" in bad.stderr


def test_reference_and_exaggeration_options(tmp_path):
    import json
    out = cli("--out", "bf", "--no-render", "--reference", "best_fit", "--exaggerate", "12", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    s = json.loads((tmp_path / "bf" / "summary.json").read_text())
    assert s["reference"]["mode"] == "best_fit" and s["settings"]["config"]["reference"]["mode"] == "best_fit"
    assert s["display"] == {"exaggeration": 12.0, "auto": False}
    for bad in ("zero", "0", "-3", "inf"):
        res = cli("--out", "x", "--no-render", "--exaggerate", bad, cwd=tmp_path)
        assert res.returncode == 2 and "--exaggerate must be a number > 0 or 'auto'" in res.stderr, bad
    res = cli("--out", "x", "--no-render", "--reference", "cmm", cwd=tmp_path)
    assert res.returncode == 2 and "invalid choice: 'cmm'" in res.stderr
    assert not (tmp_path / "x").exists()


def test_a_calibrated_run_prints_the_fresh_checks_yield_and_every_subcommand_names_folders_alike(tmp_path):
    """The calibration set's yield equals the target by construction: the fresh set's is printed.
    Every subcommand names what it wrote as the user would type it (relative to the working folder)."""
    import json

    from cli_runner import run_cli
    preset = ROOT / "presets" / "statistical_six_sigma.toml"
    out = run_cli("run", preset, "--samples", "2000", "--variants", "2", "--no-render", "--out", "cal", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    check = json.loads((tmp_path / "cal" / "summary.json").read_text())["calibration"]["check"]
    line = next(ln for ln in out.stdout.splitlines() if ln.startswith("part-level yield"))
    assert f"{100 * check['yield']:.2f}%" in line and "on a fresh sample set, calibrated to 0.9973" in line
    assert "wrote cal/ in" in out.stdout
    ex = run_cli("export", "cal", "--format", "csv", "--variants", "1", cwd=tmp_path)
    assert ex.returncode == 0 and "wrote cal_csv/ in" in ex.stdout, ex.stdout + ex.stderr
    elsewhere = tmp_path.parent / f"{tmp_path.name}_elsewhere"
    ex = run_cli("export", "cal", "--format", "csv", "--variants", "1", "--out", elsewhere, cwd=tmp_path)
    assert ex.returncode == 0 and f"wrote {elsewhere}/ in" in ex.stdout, ex.stdout + ex.stderr
