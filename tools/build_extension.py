"""Build the installable extension zips: ``make extension``.

1. Download the scipy wheels that match Blender's bundled numpy 1.26 for
   CPython 3.11 on linux-x64, windows-x64, macos-arm64 and macos-x64 into
   ``wheels/`` (kept between runs, not committed).
2. Stage the files the extension needs (``__init__.py``, the manifest,
   ``core/``, ``pse_addon/``, ``presets/``, the wheels) and write the staged
   manifest with its ``wheels`` and ``platforms`` lists.
   Every zip carries the compiled kernels of every platform (``core/native/lib``, built by
   ``tools/build_native.py``; 122 KB compressed in all): only wheels are split by platform.
3. Build one zip per platform with Blender's own builder
   (``blender_ext.py build --split-platforms``) into ``dist/`` and validate them.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import tomllib
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCIPY = "1.13.1"          # supports numpy 1.26 (Blender 4.2 - 5.0 bundle numpy 1.26)
PLATFORMS = {             # Blender platform -> pip platform tag of the wheel
    "linux-x64": "manylinux_2_17_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_12_0_arm64",
    "macos-x64": "macosx_10_9_x86_64",
}
#: Pure-Python wheels every platform gets: meshio (CAE decks) and what it needs, threadpoolctl (the
#: engine's thread count, an add-on preference).
COMMON = ["threadpoolctl==3.5.0", "meshio==5.3.5", "rich==15.0.0", "markdown-it-py==4.3.0", "mdurl==0.1.2", "pygments==2.21.0"]
PAYLOAD = ["__init__.py", "core", "pse_addon", "presets", "README.md"]


def blender_ext() -> Path:
    import bpy  # the bpy module carries Blender's extension tool
    return Path(bpy.utils.system_resource("SCRIPTS")) / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py"


def download_wheels(dest: Path) -> list[Path]:
    dest.mkdir(exist_ok=True)
    wheels = []
    for plat, tag in PLATFORMS.items():
        have = sorted(dest.glob(f"scipy-{SCIPY}-cp311-cp311-*{tag}*.whl"))
        if not have:
            print(f"downloading scipy {SCIPY} for {plat}", flush=True)
            subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                            f"scipy=={SCIPY}", "--only-binary=:all:", "--no-deps", "--python-version", "3.11",
                            "--implementation", "cp", "--abi", "cp311", "--platform", tag, "-d", str(dest)],
                           check=True)
            have = sorted(dest.glob(f"scipy-{SCIPY}-cp311-cp311-*{tag}*.whl"))
        if not have:
            raise SystemExit(f"no scipy {SCIPY} wheel found for {plat} ({tag})")
        wheels.append(have[0])
    for req in COMMON:
        name, _, version = req.partition("==")
        stem = name.replace("-", "_")
        have = sorted(dest.glob(f"{stem}-{version}-*.whl")) + sorted(dest.glob(f"{stem.lower()}-{version}-*.whl"))
        if not have:
            print(f"downloading {req}", flush=True)
            subprocess.run([sys.executable, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                            req, "--only-binary=:all:", "--no-deps", "-d", str(dest)], check=True)
            have = sorted(dest.glob(f"{stem}-{version}-*.whl")) + sorted(dest.glob(f"{stem.lower()}-{version}-*.whl"))
        if not have:
            raise SystemExit(f"no wheel found for {req}")
        wheels.append(have[0])
    return wheels


def staged_manifest(wheels: list[Path]) -> str:
    text = (ROOT / "blender_manifest.toml").read_text(encoding="utf-8")
    tomllib.loads(text)
    lines = [ln for ln in text.splitlines() if not ln.startswith(("wheels", "platforms"))]
    head, sep, rest = "\n".join(lines).partition("\n[")
    extra = ("\nplatforms = [" + ", ".join(f'"{p}"' for p in PLATFORMS) + "]\n"
             "wheels = [\n" + "".join(f'  "./wheels/{w.name}",\n' for w in wheels) + "]\n")
    return head.rstrip() + "\n" + extra + sep + rest + "\n"


def build(out: Path) -> list[Path]:
    sys.path.insert(0, str(ROOT / "tools"))
    import build_native
    libs = build_native.build()             # every platform's compiled fold (kept when up to date)
    wheels = download_wheels(ROOT / "wheels")
    out.mkdir(exist_ok=True)
    for old in out.glob("pse_variation-*.zip"):
        old.unlink()
    with tempfile.TemporaryDirectory(prefix="pse_stage_") as tmp:
        stage = Path(tmp) / "pse_variation"
        stage.mkdir()
        for name in PAYLOAD:
            src = ROOT / name
            if src.is_dir():
                shutil.copytree(src, stage / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
            else:
                shutil.copy2(src, stage / name)
        (stage / "wheels").mkdir()
        for w in wheels:
            shutil.copy2(w, stage / "wheels" / w.name)
        (stage / "blender_manifest.toml").write_text(staged_manifest(wheels), encoding="utf-8")
        tool = blender_ext()
        subprocess.run([sys.executable, str(tool), "build", "--source-dir", str(stage), "--output-dir", str(out),
                        "--split-platforms"], check=True)
    zips = sorted(out.glob("pse_variation-*.zip"))
    for z in zips:
        subprocess.run([sys.executable, str(blender_ext()), "validate", str(z)], check=True,
                       stdout=subprocess.DEVNULL)
        names = zipfile.ZipFile(z).namelist()
        bad = [n for n in names if n.split("/")[0] in ("tests", "bench", ".venv", "out", "tools", "dist")]
        if bad:
            raise SystemExit(f"{z.name} holds files it should not: {bad[:5]}")
        missing = [p.relative_to(ROOT).as_posix() for p in libs if p.relative_to(ROOT).as_posix() not in names]
        if missing:
            raise SystemExit(f"{z.name} lacks the compiled fold {missing}")
        print(f"{z.name}: {z.stat().st_size / 1e6:.1f} MB, {len(names)} files", flush=True)
    return zips


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "dist"))
    build(Path(ap.parse_args().out))


if __name__ == "__main__":
    main()
