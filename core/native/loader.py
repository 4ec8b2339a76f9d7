"""Finding, opening and shipping the compiled libraries: self-contained (the standard library and
numpy only), so that :mod:`core.analysis.cluster` can send it by value, with the libraries' bytes, to
Dask workers that cannot import this package (:func:`install`).
"""

from __future__ import annotations

import atexit
import ctypes
import hashlib
import os
import platform
import shutil
import sys
import tempfile
from pathlib import Path

EXT = {"linux": ".so", "windows": ".dll", "macos": ".dylib"}
_I64, _PTR, _F64 = ctypes.c_int64, ctypes.c_void_p, ctypes.c_double

#: The versions of the calling conventions spoken here (``pse_*_version``): a library of another
#: version is refused whole.
VERSIONS = {"pse_fold_version": 2, "pse_orient_version": 5, "pse_area_version": 2, "pse_tensor_version": 1,
            "pse_reject_version": 4, "pse_gemm_fold_version": 1}

#: Every function the libraries export, with its (result type, argument types): the one table the
#: loader, ``tools/build_native.py`` and the tests read. A library that lacks one is not used.
EXPORTS = {
    "pse_fold_tile": (None, [_PTR, _I64, _I64, _I64] + [_PTR] * 7 + [_I64]),
    "pse_gemm_fold": (None, [_PTR, _I64, _I64, _PTR, _I64, _I64] + [_PTR] * 7 + [_I64, _PTR]),
    "pse_gemm_fold_work": (_I64, [_I64, _I64]),
    "pse_orient_pairs": (None, [_I64, _I64, _I64] + [_PTR] * 6),
    "pse_orient_walk": (None, [_I64, _I64, _I64] + [_PTR] * 8),
    "pse_area_normals": (None, [_I64] + [_PTR] * 6 + [_I64, _F64, _PTR]),
    "pse_unit_normals": (None, [_I64] + [_PTR] * 3),
    "pse_tensor3": (None, [_I64] * 5 + [_PTR] * 5),
    "pse_reject_scale": (_I64, [_I64, _I64, _PTR, _PTR, _F64, _PTR]),
    "pse_reject_replace": (_I64, [_I64, _PTR, _PTR, _PTR, _I64, _PTR, _F64]),
}


def platform_name() -> str | None:
    """Blender's name of this platform (``linux-x64``, ``windows-x64``, ``macos-arm64``,
    ``macos-x64``), None elsewhere."""
    osname = {"linux": "linux", "win32": "windows", "darwin": "macos"}.get(sys.platform)
    arch = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}.get(platform.machine().lower())
    return f"{osname}-{arch}" if osname and arch else None


def cpu_features() -> dict:
    """numpy's view of this CPU and OS (which instruction sets are usable)."""
    try:
        from numpy.core._multiarray_umath import __cpu_features__ as features
    except ImportError:                                           # numpy 2
        try:
            from numpy._core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return {}
    return features


def has_avx2() -> bool:
    """AVX2 and FMA usable here (CPU and OS), as numpy's own dispatch sees it."""
    features = cpu_features()
    return bool(features.get("AVX2") and features.get("FMA3"))


def has_avx512() -> bool:
    """AVX-512F usable here (with AVX2 and FMA)."""
    return has_avx2() and bool(cpu_features().get("AVX512F"))


def runs_here(path: Path) -> bool:
    """Whether this CPU can run the library ``path`` (by its instruction set, from its name)."""
    if "avx512" in path.name:
        return has_avx512()
    return "avx2" not in path.name or has_avx2()


#: What ``PSE_NATIVE`` may say: numpy only, the widest build this CPU runs, or a narrower one.
SETTINGS = {"0": "off", "no": "off", "off": "off", "false": "off",
            "": "any", "1": "any", "yes": "any", "on": "any", "true": "any", "auto": "any", "avx512": "any",
            "avx2": "avx2", "baseline": "baseline"}


def setting() -> str:
    """``PSE_NATIVE`` read: ``off``, ``any`` (the default), ``avx2`` or ``baseline``.

    Raises
    ------
    ValueError
        For any other value (a setting the user gave is never taken as another).
    """
    value = os.environ.get("PSE_NATIVE", "1").strip().lower()
    if value not in SETTINGS:
        raise ValueError(f"PSE_NATIVE={os.environ['PSE_NATIVE']!r} is not a setting: use 0 (numpy and scipy only), "
                         "1 (the widest compiled kernels this CPU runs, the default), avx2 or baseline "
                         "(x86-64: hold them to that build)")
    return SETTINGS[value]


def disabled() -> bool:
    """``PSE_NATIVE=0`` (or no, off, false): numpy and scipy compute everything."""
    return setting() == "off"


def cap() -> str:
    """The widest instruction set ``PSE_NATIVE`` allows: ``baseline`` or ``avx2`` hold the x86-64
    libraries to that one (to compare them, or to see what a narrower CPU gets); else ``any``."""
    widest = setting()
    return "any" if widest == "off" else widest


def choose(lib_dir: Path, plat: str | None) -> Path | None:
    """The library of ``lib_dir/<plat>/`` this CPU should load (the widest it runs and
    ``PSE_NATIVE`` allows), or None if none was built for it."""
    if plat is None:
        return None
    ext = EXT[plat.split("-")[0]]
    names = ["pse_native"]
    widest = cap()
    if plat.endswith("x64") and widest != "baseline":
        wide = (["pse_native_avx512"] if has_avx512() and widest == "any" else []) + (["pse_native_avx2"] if has_avx2() else [])
        names = wide + names
    for name in names:
        path = Path(lib_dir) / plat / (name + ext)
        if path.is_file():
            return path
    return None


def open_library(path: Path):
    """The library at ``path`` with its functions' signatures set.

    Raises
    ------
    OSError
        If it does not load, speaks another version of a calling convention (:data:`VERSIONS`) or
        lacks a function of :data:`EXPORTS` (a stale build): the caller then computes with numpy.
    """
    lib = ctypes.CDLL(str(path))
    name = Path(path).name
    for symbol, want in VERSIONS.items():
        f = _symbol(lib, name, symbol)
        f.restype, f.argtypes = _I64, []
        if f() != want:
            raise OSError(f"{name}: {symbol} is {f()}, not {want}: rebuild it (make native)")
    for symbol, (restype, argtypes) in EXPORTS.items():
        f = _symbol(lib, name, symbol)
        f.restype, f.argtypes = restype, argtypes
    return lib


def _symbol(lib, name: str, symbol: str):
    try:
        return getattr(lib, symbol)
    except AttributeError:
        raise OSError(f"{name} lacks {symbol}: a stale build, rebuild it (make native)") from None


def pack(lib_dir: Path) -> dict:
    """Every library under ``lib_dir`` as ``{"<platform>/<name>": bytes}`` (for :func:`install`)."""
    return {f"{p.parent.name}/{p.name}": p.read_bytes() for p in sorted(Path(lib_dir).glob("*/pse_native*"))}


#: What :func:`install` opened, per process: {digest: (library or None, name)}.
_INSTALLED: dict = {}


def install(packed: dict):
    """On a machine without this package: the library of ``packed`` (:func:`pack`) this CPU should
    run, written into a private folder of this process (``tempfile.mkdtemp``: mode 0700, a name no
    other user can predict or take over, removed at exit) and opened. Returns ``(library, name)``,
    or ``(None, why)``."""
    if disabled():
        return None, "PSE_NATIVE=0"
    digest = hashlib.sha256(b"".join(k.encode() + v for k, v in sorted(packed.items()))).hexdigest()[:16]
    if digest in _INSTALLED:
        return _INSTALLED[digest]
    plat = platform_name()
    found = (None, f"no compiled kernels for {plat or platform.machine()} were sent")
    mine = [(key, data) for key, data in packed.items() if plat is not None and key.startswith(plat + "/")]
    if mine:
        where = Path(tempfile.mkdtemp(prefix="pse_variation_native_"))
        atexit.register(shutil.rmtree, where, True)
        try:
            for key, data in mine:
                path = where / key
                path.parent.mkdir(mode=0o700, exist_ok=True)
                path.write_bytes(data)
            path = choose(where, plat)
            if path is not None:
                found = (open_library(path), path.name)
        except OSError as exc:
            found = (None, f"the kernels sent do not load here: {exc}")
    _INSTALLED[digest] = found
    return found
