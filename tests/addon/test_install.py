"""The linux-x64 zip installs the Blender way and works from the installed copy,
with scipy from its bundled wheel (runs on each Blender version under test)."""

import json
import os
import subprocess
import sys

import bpy
from addon_helpers import ROOT

DIST = ROOT / "dist"


def linux_zip():
    zips = sorted(DIST.glob("pse_variation-*-linux_x64.zip"))
    if not zips:   # `make test` builds it first; build it here when run alone
        subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py")], check=True)
        zips = sorted(DIST.glob("pse_variation-*-linux_x64.zip"))
    return zips[-1]


def test_linux_zip_installs_and_runs_from_the_installed_copy_with_bundled_scipy():
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    run = subprocess.run([sys.executable, str(ROOT / "tests" / "addon" / "support" / "install_check.py"), str(linux_zip())],
                         capture_output=True, text=True, timeout=600, env=env)
    line = [ln for ln in run.stdout.splitlines() if ln.startswith("RESULT")]
    assert line, run.stdout[-3000:] + run.stderr[-3000:]
    out = json.loads(line[0][6:])
    assert out["blender"] == ".".join(map(str, bpy.app.version))
    assert out["install"] == ["FINISHED"] and out["enabled"]
    assert out["scipy_bundled"], out["scipy"]
    assert out["meshio_bundled"], out["meshio"]
    assert out["core_installed"], out["core"]
    assert out["fold"].startswith("native (pse_native") and out["fold_installed"], out["fold"]
    assert out["zones"] == ["FINISHED"] and out["variants"] == ["FINISHED"]
    assert out["keys"] == 5 and out["yield"] == 1.0


def test_zips_hold_only_what_the_extension_needs():
    import zipfile
    linux_zip()
    for z in sorted(DIST.glob("pse_variation-*.zip")):
        names = zipfile.ZipFile(z).namelist()
        tops = {n.split("/")[0] for n in names}
        assert tops <= {"blender_manifest.toml", "__init__.py", "README.md", "core", "pse_addon", "presets",
                        "wheels"}, (z.name, tops)
        wheels = [n.split("/")[-1] for n in names if n.endswith(".whl")]
        assert len([w for w in wheels if w.startswith("scipy-")]) == 1          # this platform's only
        assert any(w.startswith("meshio-") for w in wheels)
        # the compiled tile fold of every platform (tiny; only wheels are split by platform)
        libs = sorted(n for n in names if n.startswith("core/native/lib/"))
        x64 = [f"core/native/lib/{plat}/pse_native{wide}.{ext}" for plat, ext in
               (("linux-x64", "so"), ("macos-x64", "dylib"), ("windows-x64", "dll")) for wide in ("", "_avx2", "_avx512")]
        assert libs == sorted(x64 + ["core/native/lib/macos-arm64/pse_native.dylib"]), (z.name, libs)
