"""The compiled kernels (``fold.c``: the Monte Carlo's tile fold; ``basis.c``: the dense Bezier
weights; ``mesh.c``: the mesh's area vectors and orientation check; ``sampling.c``: the truncated
Gaussian's rejection pass), where a library was built for this machine.

The libraries live in ``lib/<platform>/``, one set per platform of the extension (``make native``,
``tools/build_native.py``): ``pse_native.<ext>`` for x86-64-v2 (SSE4.2, what Blender 4.2+ needs)
or Apple silicon, and on x86-64 ``pse_native_avx2.<ext>``, taken when the CPU has AVX2. Nothing
here is required: without a library, or with ``PSE_NATIVE=0`` in the environment, numpy and scipy
compute the same results (bit for bit for the fold, the weights, the area sums and the samples, the
same counts for the orientation).
"""

from __future__ import annotations

import ctypes
import functools
import os
import platform
import sys
from pathlib import Path

__all__ = ["PLATFORM", "fold_kernel", "orient_kernel", "area_kernel", "tensor_kernel", "reject_kernel", "describe",
           "library_path", "libraries"]

#: The versions of the calling conventions this module speaks (``pse_*_version``).
FOLD_VERSION = 2
ORIENT_VERSION = 5
AREA_VERSION = 2
TENSOR_VERSION = 1
REJECT_VERSION = 1
LIB_DIR = Path(__file__).resolve().parent / "lib"
_EXT = {"linux": ".so", "windows": ".dll", "macos": ".dylib"}
_I64, _PTR = ctypes.c_int64, ctypes.c_void_p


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
    return sorted((LIB_DIR / PLATFORM).glob("pse_native*" + _EXT[PLATFORM.split("-")[0]]))


def library_path() -> Path | None:
    """The library this machine should load, or None if none was built for it."""
    if PLATFORM is None:
        return None
    ext = _EXT[PLATFORM.split("-")[0]]
    names = (["pse_native_avx2"] if PLATFORM.endswith("x64") and _has_avx2() else []) + ["pse_native"]
    for name in names:
        path = LIB_DIR / PLATFORM / (name + ext)
        if path.is_file():
            return path
    return None


@functools.lru_cache(maxsize=None)
def load(path: Path):
    """The library at ``path`` with its functions' signatures set; OSError if it does not load or
    speaks another version."""
    lib = ctypes.CDLL(str(path))
    for name, want in (("pse_fold_version", FOLD_VERSION), ("pse_orient_version", ORIENT_VERSION),
                       ("pse_area_version", AREA_VERSION), ("pse_tensor_version", TENSOR_VERSION),
                       ("pse_reject_version", REJECT_VERSION)):
        f = getattr(lib, name)
        f.restype, f.argtypes = _I64, []
        if f() != want:
            raise OSError(f"{path.name}: {name} is {f()}, not {want}: rebuild it (make native)")
    lib.pse_fold_tile.restype = None
    lib.pse_fold_tile.argtypes = [_PTR, _I64, _I64, _I64] + [_PTR] * 7 + [_I64]
    lib.pse_orient_pairs.restype = None
    lib.pse_orient_pairs.argtypes = [_I64, _I64, _I64] + [_PTR] * 6
    lib.pse_orient_walk.restype = None
    lib.pse_orient_walk.argtypes = [_I64, _I64, _I64] + [_PTR] * 8
    lib.pse_area_normals.restype = None
    lib.pse_area_normals.argtypes = [_I64] + [_PTR] * 6 + [_I64, ctypes.c_double, _PTR]
    lib.pse_unit_normals.restype = None
    lib.pse_unit_normals.argtypes = [_I64] + [_PTR] * 3
    lib.pse_tensor3.restype = None
    lib.pse_tensor3.argtypes = [_I64] * 5 + [_PTR] * 5
    lib.pse_reject_scale.restype = _I64
    lib.pse_reject_scale.argtypes = [_I64, _I64, _PTR, _PTR, ctypes.c_double, _PTR]
    return lib


def _disabled() -> bool:
    return os.environ.get("PSE_NATIVE", "1").strip().lower() in ("0", "no", "off", "false")


def _library():
    path = None if _disabled() else library_path()
    if path is None:
        return None
    try:
        return load(path)
    except OSError:
        return None


def _function(name: str):
    lib = _library()
    return None if lib is None else getattr(lib, name)


def fold_kernel():
    """``pse_fold_tile`` as a ctypes function (it releases the GIL), or None: numpy then folds."""
    return _function("pse_fold_tile")


def orient_kernel():
    """The library with ``pse_orient_pairs`` and ``pse_orient_walk``, or None: numpy and scipy then
    check the orientation."""
    return _library()


def area_kernel():
    """The library with ``pse_area_normals`` and ``pse_unit_normals``, or None: numpy then sums the
    area vectors and normalizes them."""
    return _library()


def tensor_kernel():
    """``pse_tensor3`` as a ctypes function (it releases the GIL), or None: numpy then builds W."""
    return _function("pse_tensor3")


def reject_kernel():
    """``pse_reject_scale`` as a ctypes function, or None: numpy then finds the points outside the
    ball and scales the block."""
    return _function("pse_reject_scale")


def describe() -> str:
    """Which kernels run here, for the study's record: ``native (pse_native_avx2.so)`` or
    ``numpy (...why)``."""
    if _disabled():
        return "numpy (PSE_NATIVE=0)"
    path = library_path()
    if path is None:
        return f"numpy (no compiled kernels for {PLATFORM or platform.machine()}: make native)"
    try:
        load(path)
    except OSError as exc:
        return f"numpy ({path.name} does not load: {exc})"
    return f"native ({path.name})"
