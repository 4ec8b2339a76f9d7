"""Build the compiled tile fold for every platform of the extension: ``make native``.

Cross-compiles ``core/native/fold.c`` with zig's C compiler (the ``ziglang`` wheel from PyPI, in
``requirements.txt``) into ``core/native/lib/<platform>/``. The libraries link no C runtime and
import nothing, so one build serves every machine of a platform. Up-to-date libraries are kept.

=============  ========================  ==========================================
platform       library                   instruction set
=============  ========================  ==========================================
linux-x64      pse_fold.so               x86-64-v2 (SSE4.2, Blender 4.2's minimum)
               pse_fold_avx2.so          x86-64-v2 + AVX2 (taken when the CPU has it)
windows-x64    pse_fold.dll, _avx2.dll   the same
macos-x64      pse_fold.dylib, _avx2     the same
macos-arm64    pse_fold.dylib            Apple M1 (NEON)
=============  ========================  ==========================================
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCE = ROOT / "core" / "native" / "fold.c"
LIB = ROOT / "core" / "native" / "lib"
X64 = ["-mcpu=x86_64_v2"]
AVX2 = X64 + ["-mavx2"]
#: (platform, zig target, file name, flags)
TARGETS = [
    ("linux-x64", "x86_64-linux-gnu", "pse_fold.so", X64 + ["-fPIC"]),
    ("linux-x64", "x86_64-linux-gnu", "pse_fold_avx2.so", AVX2 + ["-fPIC"]),
    ("windows-x64", "x86_64-windows-gnu", "pse_fold.dll", X64),
    ("windows-x64", "x86_64-windows-gnu", "pse_fold_avx2.dll", AVX2),
    ("macos-x64", "x86_64-macos", "pse_fold.dylib", X64),
    ("macos-x64", "x86_64-macos", "pse_fold_avx2.dylib", AVX2),
    ("macos-arm64", "aarch64-macos", "pse_fold.dylib", ["-mcpu=apple_m1"]),
]
# No fast-math: the products must round as numpy's do (the results are bit-identical).
COMMON = ["-O3", "-shared", "-nostdlib", "-fno-sanitize=all"]


def outputs() -> list[Path]:
    return [LIB / plat / name for plat, _, name, _ in TARGETS]


def up_to_date() -> bool:
    newest = max(SOURCE.stat().st_mtime, Path(__file__).stat().st_mtime)
    return all(p.is_file() and p.stat().st_mtime >= newest for p in outputs())


def build(force: bool = False) -> list[Path]:
    if not force and up_to_date():
        return outputs()
    import importlib.util
    if importlib.util.find_spec("ziglang") is None:
        raise SystemExit("the compiled fold needs zig's C compiler: pip install ziglang (requirements.txt)")
    built = []
    for plat, target, name, flags in TARGETS:
        out = LIB / plat / name
        out.parent.mkdir(parents=True, exist_ok=True)
        strip = [] if plat.startswith("macos") else ["-s"]     # zig's Mach-O linker strips by itself
        cmd = [sys.executable, "-m", "ziglang", "cc", *COMMON, *strip, "-target", target, *flags,
               str(SOURCE), "-o", str(out)]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode:
            raise SystemExit(f"building {plat}/{name} failed:\n{run.stderr.strip()}")
        for junk in out.parent.glob("*"):                      # the linker's import library
            if junk.suffix in (".lib", ".pdb", ".o"):
                junk.unlink()
        built.append(out)
    total = sum(p.stat().st_size for p in built)
    print(f"compiled fold: {len(built)} libraries for {len({t[0] for t in TARGETS})} platforms, "
          f"{total / 1024:.0f} KiB in all", flush=True)
    return built


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the libraries are up to date")
    build(ap.parse_args().force)


if __name__ == "__main__":
    main()
