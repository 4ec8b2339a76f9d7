"""The compiled fold of deviation tiles (``fold.c``), where it was built for this machine.

The libraries live in ``lib/<platform>/``, one per platform of the extension (``make native``,
:mod:`tools.build_native`): ``pse_fold.<ext>`` for x86-64-v2 (SSE4.2, what Blender 4.2+ needs) or
Apple silicon, and on x86-64 ``pse_fold_avx2.<ext>``, taken when the CPU has AVX2. Nothing here is
required: without a library, or with ``PSE_NATIVE=0`` in the environment, numpy makes the same
reductions, bit for bit, in four passes instead of one.
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import sys
from pathlib import Path

__all__ = ["PLATFORM", "fold_kernel", "describe", "library_path", "libraries"]

#: The version of ``pse_fold_tile``'s calling convention this module speaks (``pse_fold_version``).
ABI_VERSION = 2
LIB_DIR = Path(__file__).resolve().parent / "lib"
_EXT = {"linux": ".so", "windows": ".dll", "macos": ".dylib"}


def _platform() -> str | None:
    """Blender's name of this platform (``linux-x64``, ``windows-x64``, ``macos-arm64``,
    ``macos-x64``), None elsewhere."""
    osname = {"linux": "linux", "win32": "windows", "darwin": "macos"}.get(sys.platform)
    arch = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(platform.machine().lower())
    return f"{osname}-{arch}" if osname and arch else None


PLATFORM = _platform()


def _has_avx2() -> bool:
    """AVX2 usable here (CPU and OS), as numpy's own dispatch sees it."""
    try:
        from numpy.core._multiarray_umath import __cpu_features__ as features
    except ImportError:                                           # numpy 2
        try:
            from numpy._core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return False
    return bool(features.get("AVX2"))


def libraries() -> list[Path]:
    """Every library built for this platform (the baseline and, on x86-64, the AVX2 one)."""
    if PLATFORM is None:
        return []
    return sorted((LIB_DIR / PLATFORM).glob("pse_fold*" + _EXT[PLATFORM.split("-")[0]]))


def library_path() -> Path | None:
    """The library this machine should load, or None if none was built for it."""
    if PLATFORM is None:
        return None
    ext = _EXT[PLATFORM.split("-")[0]]
    names = (["pse_fold_avx2"] if PLATFORM.endswith("x64") and _has_avx2() else []) + ["pse_fold"]
    for name in names:
        path = LIB_DIR / PLATFORM / (name + ext)
        if path.is_file():
            return path
    return None


@functools.lru_cache(maxsize=None)
def _load(path: Path):
    lib = ctypes.CDLL(str(path))
    lib.pse_fold_version.restype = ctypes.c_int64
    lib.pse_fold_version.argtypes = []
    if lib.pse_fold_version() != ABI_VERSION:
        raise OSError(f"{path.name} speaks version {lib.pse_fold_version()}, not {ABI_VERSION}: rebuild it (make native)")
    f = lib.pse_fold_tile
    f.restype = None
    f.argtypes = [ctypes.c_void_p, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64] + [ctypes.c_void_p] * 7 + [ctypes.c_int64]
    return f


def _disabled() -> bool:
    return os.environ.get("PSE_NATIVE", "1").strip().lower() in ("0", "no", "off", "false")


def fold_kernel():
    """``pse_fold_tile`` as a ctypes function (it releases the GIL), or None: numpy then folds."""
    path = None if _disabled() else library_path()
    if path is None:
        return None
    try:
        return _load(path)
    except OSError:
        return None


def describe() -> str:
    """Which fold runs here, for the study's record: ``native (pse_fold_avx2.so)`` or
    ``numpy (...why)``."""
    if _disabled():
        return "numpy (PSE_NATIVE=0)"
    path = library_path()
    if path is None:
        return f"numpy (no compiled fold for {PLATFORM or platform.machine()}: make native)"
    try:
        _load(path)
    except OSError as exc:
        return f"numpy ({path.name} does not load: {exc})"
    return f"native ({path.name})"
