"""The compiled kernels (``gemm_fold.c``: the Monte Carlo's deviation tiles, computed and folded in
registers; ``fold.c``: the fold of a tile in memory; ``basis.c``: the dense Bezier
weights; ``mesh.c``: the mesh's area vectors and orientation check; ``sampling.c``: the truncated
Gaussian's rejection passes), where a library was built for this machine. Callers get typed
wrappers (:mod:`.kernels`) or ctypes functions, never the library; a library that does not load,
speaks another version or lacks an export is not used (:func:`problem` says why) and numpy
computes instead.

The libraries live in ``lib/<platform>/``, one set per platform of the extension (``make native``,
``tools/build_native.py``): ``pse_native.<ext>`` for x86-64-v2 (SSE4.2, what Blender 4.2+ needs)
or Apple silicon, and on x86-64 ``pse_native_avx2.<ext>`` (AVX2 and FMA) and
``pse_native_avx512.<ext>`` (AVX-512F), the widest this CPU runs. Nothing here is required: without a
library, or with ``PSE_NATIVE=0`` in the environment, numpy and scipy compute the same results (bit
for bit for the fold, the weights, the area sums and the samples, the same counts for the
orientation; the fused tiles within float32 rounding, as numpy's GEMM sums in another order).
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path

from . import kernels, loader
from .loader import runs_here

__all__ = ["PLATFORM", "fold_kernel", "gemm_fold_kernel", "runs_here", "orient_kernel", "area_kernel",
           "tensor_kernel", "reject_kernel", "describe", "problem", "library_path", "libraries", "load"]

LIB_DIR = Path(__file__).resolve().parent / "lib"
_EXT = loader.EXT
PLATFORM = loader.platform_name()
_has_avx2, _has_avx512 = loader.has_avx2, loader.has_avx512


def libraries() -> list[Path]:
    """Every library built for this platform (the baseline and, on x86-64, the AVX2 and AVX-512 ones)."""
    if PLATFORM is None:
        return []
    return sorted((LIB_DIR / PLATFORM).glob("pse_native*" + _EXT[PLATFORM.split("-")[0]]))


def library_path() -> Path | None:
    """The library this machine should load, or None if none was built for it."""
    return loader.choose(LIB_DIR, PLATFORM)


@functools.lru_cache(maxsize=None)
def packed() -> dict:
    """Every platform's libraries as bytes, for machines without this package (:func:`loader.install`);
    read once a process (a study sends them with each of its Monte Carlos)."""
    return loader.pack(LIB_DIR)


@functools.lru_cache(maxsize=None)
def load(path: Path):
    """The library at ``path`` with its functions' signatures set (once a process); OSError if it
    does not load or speaks another version."""
    return loader.open_library(path)


_disabled = loader.disabled


def _library():
    """The library to use, or None (numpy): chosen once a process for each ``PSE_NATIVE`` value
    (the choice reads the file system, 30-90 us, and the sampler asks once a block)."""
    return _chosen(LIB_DIR, loader.setting())


@functools.lru_cache(maxsize=None)
def _chosen(lib_dir: Path, setting: str):
    path = None if setting == "off" else loader.choose(lib_dir, PLATFORM)
    if path is None:
        return None
    try:
        return load(path)
    except OSError:
        return None


def fold_kernel():
    """``pse_fold_tile`` (a ctypes function; it releases the GIL), or None: numpy then folds. Its
    arguments are checked by :func:`core.analysis.tile_reductions.native_folder` once per plan."""
    lib = _library()
    return None if lib is None else lib.pse_fold_tile


def gemm_fold_kernel():
    """``(pse_gemm_fold, pse_gemm_fold_work)``: the tile's products and fold in one pass (it releases
    the GIL) and the size of its work space; or None: numpy's GEMM and the fold of
    :func:`fold_kernel` then run. Checked by :func:`core.analysis.tile_reductions.fused_folder`."""
    lib = _library()
    return None if lib is None else (lib.pse_gemm_fold, lib.pse_gemm_fold_work)


def orient_kernel() -> kernels.OrientKernels | None:
    """The orientation check's kernels (typed), or None: numpy and scipy then check it."""
    lib = _library()
    return None if lib is None else kernels.OrientKernels(lib)


def area_kernel() -> kernels.AreaKernels | None:
    """The area vectors' and unit normals' kernels (typed), or None: numpy then computes them."""
    lib = _library()
    return None if lib is None else kernels.AreaKernels(lib)


def tensor_kernel() -> kernels.TensorKernel | None:
    """The dense Bezier weights' kernel (typed; it releases the GIL), or None: numpy then builds W."""
    lib = _library()
    return None if lib is None else kernels.TensorKernel(lib)


def reject_kernel() -> kernels.RejectKernels | None:
    """The truncated Gaussian's rejection passes (typed) over a block numpy drew, or None: numpy
    then does them."""
    lib = _library()
    return None if lib is None else kernels.RejectKernels(lib)


def problem() -> str | None:
    """Why a library built for this machine is not used (it does not load, speaks another version
    or lacks an export), for the study's notes; None when it is used, or none was built, or
    ``PSE_NATIVE=0`` asks for numpy."""
    if _disabled():
        return None
    path = library_path()
    if path is None:
        return None
    try:
        load(path)
    except OSError as exc:
        return f"the compiled kernels are not used, numpy computes the same results: {exc}"
    return None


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
