"""Finding, opening and shipping the compiled libraries: self-contained (the standard library and
numpy only), so that :mod:`core.analysis.cluster` can send it by value, with the libraries' bytes, to
Dask workers that cannot import this package (:func:`install`).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import sys
import tempfile
from pathlib import Path

#: The versions of the calling conventions spoken here (``pse_*_version``).
VERSIONS = {"pse_fold_version": 2, "pse_orient_version": 5, "pse_area_version": 2, "pse_tensor_version": 1,
            "pse_reject_version": 3, "pse_gemm_fold_version": 1}
EXT = {"linux": ".so", "windows": ".dll", "macos": ".dylib"}
_I64, _PTR = ctypes.c_int64, ctypes.c_void_p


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
    """The library at ``path`` with its functions' signatures set; OSError if it does not load or
    speaks another version."""
    lib = ctypes.CDLL(str(path))
    for name, want in VERSIONS.items():
        f = getattr(lib, name)
        f.restype, f.argtypes = _I64, []
        if f() != want:
            raise OSError(f"{Path(path).name}: {name} is {f()}, not {want}: rebuild it (make native)")
    lib.pse_fold_tile.restype = None
    lib.pse_fold_tile.argtypes = [_PTR, _I64, _I64, _I64] + [_PTR] * 7 + [_I64]
    lib.pse_gemm_fold.restype = None
    lib.pse_gemm_fold.argtypes = [_PTR, _I64, _I64, _PTR, _I64, _I64] + [_PTR] * 7 + [_I64, _PTR]
    lib.pse_gemm_fold_work.restype = _I64
    lib.pse_gemm_fold_work.argtypes = [_I64, _I64]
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
    lib.pse_reject_replace.restype = _I64
    lib.pse_reject_replace.argtypes = [_I64, _PTR, _PTR, _PTR, _I64, _PTR, ctypes.c_double]
    lib.pse_normal_fill.restype = None
    lib.pse_normal_fill.argtypes = [_I64] + [_PTR] * 6
    lib.pse_reject_draw.restype = _I64
    lib.pse_reject_draw.argtypes = [_I64, _I64, _PTR, _PTR, ctypes.c_double] + [_PTR] * 6
    return lib


def pack(lib_dir: Path) -> dict:
    """Every library under ``lib_dir`` as ``{"<platform>/<name>": bytes}`` (for :func:`install`)."""
    return {f"{p.parent.name}/{p.name}": p.read_bytes() for p in sorted(Path(lib_dir).glob("*/pse_native*"))}


#: Where :func:`install` keeps what it opened, per process: {digest: (library or None, name)}.
_INSTALLED: dict = {}


def install(packed: dict):
    """On a machine without this package: the library of ``packed`` (:func:`pack`) this CPU should
    run, written into a folder of the temporary directory named by the bytes' digest (written once
    per machine, atomically, so worker processes may race) and opened. Returns ``(library, name)``,
    or ``(None, why)``."""
    if disabled():
        return None, "PSE_NATIVE=0"
    digest = hashlib.sha256(b"".join(k.encode() + v for k, v in sorted(packed.items()))).hexdigest()[:16]
    if digest in _INSTALLED:
        return _INSTALLED[digest]
    plat = platform_name()
    where = Path(tempfile.gettempdir()) / f"pse_variation_native_{digest}"
    found = (None, f"no compiled kernels for {plat or platform.machine()} were sent")
    try:
        for key, data in packed.items():
            if plat is None or not key.startswith(plat + "/"):
                continue
            path = where / key
            if not path.is_file() or path.read_bytes() != data:
                path.parent.mkdir(parents=True, exist_ok=True)
                tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
                try:
                    tmp.write_bytes(data)
                    os.replace(tmp, path)
                finally:
                    tmp.unlink(missing_ok=True)         # nothing half-written is left behind
        path = choose(where, plat)
        if path is not None:
            found = (open_library(path), path.name)
    except OSError as exc:
        found = (None, f"the kernels sent do not load here: {exc}")
    _INSTALLED[digest] = found
    return found
