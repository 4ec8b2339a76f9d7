"""Build the compiled kernels for every platform of the extension: ``make native``.

Cross-compiles ``core/native/gemm_fold.c`` (the Monte Carlo's tiles, computed and folded in
registers), ``fold.c`` (the fold of a tile in memory), ``basis.c`` (the dense Bezier
weights), ``mesh.c`` (the mesh's area vectors and orientation check) and ``sampling.c`` (the truncated
Gaussian's draws and rejection passes) into one library per instruction set with zig's C compiler (the
``ziglang`` wheel from PyPI, in ``requirements.txt``) into ``core/native/lib/<platform>/``. The
libraries link no C runtime and import nothing, so one build serves every machine of a platform.
Up-to-date libraries are kept.

=============  ==========================  ==========================================
platform       library                     instruction set
=============  ==========================  ==========================================
linux-x64      pse_native.so               x86-64-v2 (SSE4.2, Blender 4.2's minimum)
               pse_native_avx2.so          x86-64-v2 + AVX2 + FMA (taken when the CPU has them)
               pse_native_avx512.so        the same + AVX-512F (taken before AVX2 when it runs)
windows-x64    pse_native.dll, _avx2.dll,  the same
               _avx512.dll
macos-x64      pse_native.dylib, _avx2,    the same
               _avx512
macos-arm64    pse_native.dylib            Apple M1 (NEON)
=============  ==========================  ==========================================
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = [ROOT / "core" / "native" / name for name in ("fold.c", "gemm_fold.c", "mesh.c", "basis.c", "sampling.c")]
HEADERS = [ROOT / "core" / "native" / "simd.h"]
LIB = ROOT / "core" / "native" / "lib"
X64 = ["-mcpu=x86_64_v2"]
AVX2 = X64 + ["-mavx2", "-mfma"]
AVX512 = AVX2 + ["-mavx512f"]
#: (platform, zig target, file name, flags). Every target's link refuses an undefined symbol (Windows
#: and macOS by default, Linux by -z defs): a loop the compiler turned into memset would otherwise
#: only fail when loaded.
TARGETS = [
    ("linux-x64", "x86_64-linux-gnu", "pse_native.so", X64 + ["-fPIC", "-Wl,-z,defs"]),
    ("linux-x64", "x86_64-linux-gnu", "pse_native_avx2.so", AVX2 + ["-fPIC", "-Wl,-z,defs"]),
    ("linux-x64", "x86_64-linux-gnu", "pse_native_avx512.so", AVX512 + ["-fPIC", "-Wl,-z,defs"]),
    ("windows-x64", "x86_64-windows-gnu", "pse_native.dll", X64),
    ("windows-x64", "x86_64-windows-gnu", "pse_native_avx2.dll", AVX2),
    ("windows-x64", "x86_64-windows-gnu", "pse_native_avx512.dll", AVX512),
    ("macos-x64", "x86_64-macos", "pse_native.dylib", X64),
    ("macos-x64", "x86_64-macos", "pse_native_avx2.dylib", AVX2),
    ("macos-x64", "x86_64-macos", "pse_native_avx512.dylib", AVX512),
    ("macos-arm64", "aarch64-macos", "pse_native.dylib", ["-mcpu=apple_m1"]),
]
# No fast-math and no fused multiply-adds the code does not ask for: the products must round as
# numpy's do (the fold's results are bit-identical); gemm_fold.c's intrinsics fuse on purpose.
# No errno either: square roots are then the instruction, correctly rounded as numpy's.
COMMON = ["-O3", "-shared", "-nostdlib", "-fno-sanitize=all", "-ffp-contract=off", "-fno-math-errno"]


def outputs() -> list[Path]:
    return [LIB / plat / name for plat, _, name, _ in TARGETS]


def up_to_date() -> bool:
    newest = max([p.stat().st_mtime for p in SOURCES + HEADERS] + [Path(__file__).stat().st_mtime])
    return all(p.is_file() and p.stat().st_mtime >= newest for p in outputs())


def build(force: bool = False) -> list[Path]:
    if not force and up_to_date():
        return outputs()
    import importlib.util
    if importlib.util.find_spec("ziglang") is None:
        raise SystemExit("the compiled kernels need zig's C compiler: pip install ziglang (requirements.txt)")
    built = []
    for plat, target, name, flags in TARGETS:
        out = LIB / plat / name
        out.parent.mkdir(parents=True, exist_ok=True)
        strip = [] if plat.startswith("macos") else ["-s"]     # zig's Mach-O linker strips by itself
        cmd = [sys.executable, "-m", "ziglang", "cc", *COMMON, *strip, "-target", target, *flags,
               *map(str, SOURCES), "-o", str(out)]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode:
            raise SystemExit(f"building {plat}/{name} failed:\n{run.stderr.strip()}")
        for junk in out.parent.glob("*"):                      # the linker's import library
            if junk.suffix in (".lib", ".pdb", ".o"):
                junk.unlink()
        built.append(out)
    check_exports(built)
    total = sum(p.stat().st_size for p in built)
    print(f"compiled kernels: {len(built)} libraries for {len({t[0] for t in TARGETS})} platforms, "
          f"{total / 1024:.0f} KiB in all", flush=True)
    return built


def exported_names() -> list[str]:
    """Every function the loader sets up (``core/native/loader.py``: its export and version tables)."""
    sys.path.insert(0, str(ROOT / "core" / "native"))
    try:
        import loader  # self-contained: the standard library and numpy
    finally:
        sys.path.pop(0)
    return sorted([*loader.EXPORTS, *loader.VERSIONS])


def check_exports(paths) -> None:
    """Refuse a build that lacks a function the loader expects (a source left out, a renamed export)."""
    names = exported_names()
    for path in paths:
        data = Path(path).read_bytes()
        missing = [n for n in names if n.encode() not in data]
        if missing:
            raise SystemExit(f"{path.relative_to(ROOT)} lacks {', '.join(missing)}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="rebuild even if the libraries are up to date")
    build(ap.parse_args().force)


if __name__ == "__main__":
    main()
