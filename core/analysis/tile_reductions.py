"""Exact reductions of deviation tiles — self-contained (numpy and scipy only).

Workers of a Dask cluster receive this module by value (:mod:`core.analysis.cluster`), so they need
neither this package nor its import name; a local run calls the same functions from its threads.
Everything here is order-free: max, min and integer counts.

A *plan* is a plain dict: ``V``, ``blocks`` [(lo, hi)], ``A_blocks`` (float32 (3g, hi - lo) arrays
or sparse), ``block_req`` [bool], ``req`` (V,) bool, ``ratio`` (V,) float32 (``upper / -lower``),
``symmetric`` (bool), ``vertex_block`` (int), and for the compiled fold ``wpos``, ``wneg`` (V,)
float32 (1 and ``-ratio``, or -1 when symmetric, where required; 0 elsewhere), ``block_any`` [bool]
(any vertex required) and ``block_unit`` [bool] (all required and symmetric).

``kernel`` is the compiled one-pass fold (:func:`core.native.fold_kernel`) or None for numpy's four
passes; both give the same bits. ``fused`` is the pair ``(pse_gemm_fold, pse_gemm_fold_work)``, whose
first computes a dense tile and folds it in registers (:func:`core.native.gemm_fold_kernel`), taken for blocks of
at most :data:`FUSED_MAX_K` coordinates: its sums run in another order than numpy's GEMM (results
within float32 rounding of the unfused path's), and in the same order for every element, so they do
not depend on the tiles, the chunks or the workers either.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

#: The largest 3g the fused kernel takes. Measured (1024 samples x blocks of 512 vertices, one core,
#: AVX-512 against numpy's AVX-512 GEMM + the compiled fold): 3g = 72 1.02x vs 1.48x the bare GEMM,
#: 192 1.06x vs 1.26x, 768 1.08x vs 1.09x, 1536 1.11x vs 1.03x: past a few hundred products per
#: deviation the GEMM's own blocking wins and the fold's share is small.
FUSED_MAX_K = 512


def empty_totals(V: int):
    """Per-vertex (vmax, vmin, exceed): float32, float32, int64, shape (V,) each."""
    return (np.full(V, -np.inf, dtype=np.float32), np.full(V, np.inf, dtype=np.float32),
            np.zeros(V, dtype=np.int64))


def tile(plan: dict, b: int, X: np.ndarray, buf: np.ndarray) -> np.ndarray:
    """Scaled deviations of samples ``X`` (q, 3g) float32 on block ``b``: a view of ``buf``."""
    lo, hi = plan["blocks"][b]
    D = buf[: len(X), : hi - lo]
    A = plan["A_blocks"][b]
    if sp.issparse(A):
        D[...] = (A.T @ X.T).T
    else:
        np.matmul(X, A, out=D)
    return D


def fold(plan: dict, D: np.ndarray, b: int, totals, pos: np.ndarray, neg: np.ndarray) -> None:
    """Fold tile ``D`` (q, hi - lo) of block ``b`` into ``totals`` (vmax, vmin, exceed) with numpy;
    ``pos`` / ``neg`` (q,), the largest ``d / upper`` and ``d / lower`` per sample, are updated."""
    vmax, vmin, exceed = totals
    lo, hi = plan["blocks"][b]
    symmetric = plan["symmetric"]
    np.maximum(vmax[lo:hi], D.max(axis=0), out=vmax[lo:hi])
    np.minimum(vmin[lo:hi], D.min(axis=0), out=vmin[lo:hi])
    all_req = plan["block_req"][b]
    r_b = plan["req"][lo:hi]
    Dr = D if all_req else D[:, r_b]
    if Dr.shape[1] == 0:
        return
    row_pos = Dr.max(axis=1)
    if symmetric:
        row_neg = -Dr.min(axis=1)
    else:
        rb = plan["ratio"][lo:hi] if all_req else plan["ratio"][lo:hi][r_b]
        row_neg = (-Dr * rb).max(axis=1)
    np.maximum(pos, row_pos, out=pos)
    np.maximum(neg, row_neg, out=neg)
    # Only samples that leave the zone somewhere in this block can add exceedances: count over
    # those rows only (few, even when many samples fail somewhere).
    fail = np.flatnonzero((row_pos > 1) | (row_neg > 1))
    if not len(fail):
        return
    Dh = Dr[fail]
    if symmetric:
        out = np.greater(np.abs(Dh, out=Dh), 1)
    else:
        out = (Dh > 1) | (-Dh * rb > 1)
    counts = out.view(np.uint8).sum(axis=0, dtype=np.int64)
    if all_req:
        exceed[lo:hi] += counts
    else:
        exceed[lo + np.flatnonzero(r_b)] += counts


def rho_of_blocks(plan: dict, X: np.ndarray, totals, buf: np.ndarray, first: int = 0, step: int = 1,
                  kernel=None, fused=None, work: np.ndarray | None = None) -> np.ndarray:
    """rho (q,) of samples ``X`` over the blocks first, first + step, ... (folded into ``totals``).

    ``fused`` with ``work`` (:func:`fused_work`) computes the dense blocks' tiles in registers
    (see the module's docstring); ``buf`` then serves only sparse blocks."""
    pos = np.full(len(X), -np.inf, dtype=np.float32)
    neg = np.full(len(X), -np.inf, dtype=np.float32)
    blocks = range(first, len(plan["blocks"]), step)
    if fused is not None and uses_fused(plan, fused):
        fold_fused = fused_folder(plan, fused, totals, X, work, pos, neg)
        fold_native = None if kernel is None else native_folder(plan, kernel, totals, buf, pos, neg)
        for b in blocks:
            if sp.issparse(plan["A_blocks"][b]):
                D = tile(plan, b, X, buf)
                if fold_native is None:
                    fold(plan, D, b, totals, pos, neg)
                else:
                    fold_native(D, b)
            else:
                fold_fused(b)
    elif kernel is None:
        for b in blocks:
            fold(plan, tile(plan, b, X, buf), b, totals, pos, neg)
    else:
        fold_native = native_folder(plan, kernel, totals, buf, pos, neg)
        for b in blocks:
            fold_native(tile(plan, b, X, buf), b)
    return np.maximum(pos, neg)


def native_folder(plan: dict, kernel, totals, buf: np.ndarray, pos: np.ndarray, neg: np.ndarray):
    """``fold_native(D, b)``: :func:`fold` by the compiled kernel, for tiles that are views of
    ``buf``. The addresses are taken once here: a tile then costs one foreign call, which releases
    the GIL, instead of a dozen array lookups."""
    vmax, vmin, exceed = totals
    _check_fold_arrays(plan, totals, pos, neg)
    _require(isinstance(buf, np.ndarray) and buf.dtype == np.float32 and buf.ndim == 2 and buf.strides[1] == 4
             and buf.flags.writeable and buf.shape[0] >= len(pos) and buf.shape[1] >= max(
                 (hi - lo for lo, hi in plan["blocks"]), default=0),
             "buf: the fold needs a writable float32 (q, block) array with unit stride along a row")
    blocks, block_any, unit = plan["blocks"], plan["block_any"], plan["block_unit"]
    d_p, ld = buf.ctypes.data, buf.strides[0] // 4
    vmax_p, vmin_p, exc_p = vmax.ctypes.data, vmin.ctypes.data, exceed.ctypes.data
    wpos_p, wneg_p = plan["wpos"].ctypes.data, plan["wneg"].ctypes.data
    pos_p, neg_p = pos.ctypes.data, neg.ctypes.data

    def fold_native(D, b):
        lo, hi = blocks[b]
        if not block_any[b]:                  # nothing required here: rho and counts are untouched
            np.maximum(vmax[lo:hi], D.max(axis=0), out=vmax[lo:hi])
            np.minimum(vmin[lo:hi], D.min(axis=0), out=vmin[lo:hi])
            return
        # Where a block has unrequired vertices their weights are 0: a term 0 cannot change a
        # sample's rho, which is >= 0 once any vertex of the block is required.
        kernel(d_p, D.shape[0], hi - lo, ld, vmax_p + 4 * lo, vmin_p + 4 * lo, wpos_p + 4 * lo, wneg_p + 4 * lo,
               pos_p, neg_p, exc_p + 8 * lo, unit[b])

    return fold_native


def uses_fused(plan: dict, fused) -> bool:
    """Whether ``fused`` computes this plan's dense tiles (3g at most :data:`FUSED_MAX_K`)."""
    return fused is not None and 0 < 3 * plan_g(plan) <= FUSED_MAX_K


def plan_g(plan: dict) -> int:
    """Control points of a plan (its blocks have 3g rows)."""
    return plan["A_blocks"][0].shape[0] // 3 if plan["A_blocks"] else 0


class KernelArgumentError(ValueError):
    """An array handed to a compiled kernel is not what it reads or writes (the same error as
    :class:`core.native.kernels.KernelArgumentError`; this module stays self-contained)."""


def _require(ok: bool, what: str) -> None:
    """The checks of an array before its address reaches C: a real error (asserts vanish under -O)."""
    if not ok:
        raise KernelArgumentError(what)


def _floats(name: str, a, n: int | None = None, writable: bool = True) -> None:
    _require(isinstance(a, np.ndarray) and a.dtype == np.float32 and a.flags.c_contiguous
             and (a.flags.writeable or not writable) and (n is None or a.shape == (n,)),
             f"{name}: the kernel needs a C-contiguous float32 array" + (f" of {n}" if n else "")
             + (" it can write" if writable else ""))


def _check_fold_arrays(plan: dict, totals, pos: np.ndarray, neg: np.ndarray) -> None:
    """What both compiled folds read and write: the plan's weights and the per-vertex and
    per-sample accumulators."""
    vmax, vmin, exceed = totals
    V = plan["V"]
    for name, a in (("vmax", vmax), ("vmin", vmin)):
        _floats(name, a, V)
    for name in ("wpos", "wneg"):
        _floats(name, plan[name], V, writable=False)
    _floats("pos", pos)
    _floats("neg", neg, len(pos))
    _require(isinstance(exceed, np.ndarray) and exceed.dtype == np.int64 and exceed.shape == (V,)
             and exceed.flags.c_contiguous, f"exceed: the kernel needs a C-contiguous int64 array of {V}")
    _require(all(0 <= lo <= hi <= V for lo, hi in plan["blocks"]), f"blocks must lie in 0..{V}")


def fused_work(fused, q: int, k: int) -> np.ndarray:
    """Work space of the fused kernel for ``q`` samples of ``k`` coordinates (one per thread)."""
    return np.empty(int(fused[1](q, k)), dtype=np.float32)


def fused_folder(plan: dict, fused, totals, X: np.ndarray, work: np.ndarray, pos: np.ndarray, neg: np.ndarray):
    """``fold_fused(b)``: dense block ``b``'s tile ``X A_b`` computed and folded by the compiled
    kernel (one foreign call a block; the addresses are taken once here)."""
    vmax, vmin, exceed = totals
    X = np.ascontiguousarray(X, dtype=np.float32)
    q, k = X.shape
    call, work_size = fused
    _check_fold_arrays(plan, totals, pos, neg)
    _require(len(pos) == q, f"pos: {len(pos)} samples, X has {q}")
    _floats("work", work)
    _require(len(work) >= work_size(q, k), f"work: {len(work)} floats, the kernel needs {work_size(q, k)}")
    blocks, block_any, unit, A_blocks = plan["blocks"], plan["block_any"], plan["block_unit"], plan["A_blocks"]
    for b, A in enumerate(A_blocks):
        lo, hi = blocks[b]
        _require(sp.issparse(A) or (A.dtype == np.float32 and A.flags.c_contiguous and A.shape == (k, hi - lo)),
                 f"block {b}: the fused kernel needs a C-contiguous float32 ({k}, {hi - lo}) array")
    vmax_p, vmin_p, exc_p = vmax.ctypes.data, vmin.ctypes.data, exceed.ctypes.data
    wpos_p, wneg_p = plan["wpos"].ctypes.data, plan["wneg"].ctypes.data
    # A block without required vertices has weights 0: its terms would put 0 into a sample's rho,
    # so they go to scratch instead (its counts stay 0: 0 > 1 is false).
    scratch = np.empty(2 * q, dtype=np.float32)
    x_p, work_p = X.ctypes.data, work.ctypes.data

    def fold_fused(b):
        lo, hi = blocks[b]
        A = A_blocks[b]
        p, n = (pos.ctypes.data, neg.ctypes.data) if block_any[b] else (scratch.ctypes.data, scratch.ctypes.data + 4 * q)
        call(x_p, q, k, A.ctypes.data, hi - lo, hi - lo, vmax_p + 4 * lo, vmin_p + 4 * lo, wpos_p + 4 * lo,
             wneg_p + 4 * lo, p, n, exc_p + 8 * lo, unit[b], work_p)

    fold_fused.X = X                               # keep the contiguous copy alive with the closure
    return fold_fused


def worker_library(plan: dict):
    """``(fold kernel, fused pair, description)``: the compiled kernels for a Dask worker's
    :func:`reduce_group`.

    This package's own where the worker can import it (a worker on the machine of the run, or of
    the same installation); else the libraries the client sent with the plan (``plan["native"]``:
    the installer of :mod:`core.native.loader` and the libraries' bytes), so every worker computes
    the same bits as the client would; else None (numpy: the fold's bits, the fused tiles' within
    float32 rounding)."""
    try:
        from core import native
    except ImportError:
        shipped = plan.get("native")
        if shipped is None:
            return None, None, "numpy (this package is not importable here)"
        install, packed = shipped
        lib, name = install(packed)
        if lib is None:
            return None, None, f"numpy ({name})"
        return lib.pse_fold_tile, (lib.pse_gemm_fold, lib.pse_gemm_fold_work), f"native ({name}, sent by the client)"
    return native.fold_kernel(), native.gemm_fold_kernel(), native.describe()


def worker_fold(plan: dict | None = None) -> str:
    """Which kernels :func:`reduce_group` runs in this process (``native (...)`` or ``numpy (...)``)."""
    return worker_library(plan or {})[2]


def reduce_group(plan: dict, X32: np.ndarray, chunk: int):
    """One task: samples ``X32`` (n, 3g) float32, ``chunk`` at a time, in one thread.

    Returns
    -------
    rho : ndarray, shape (n,)
    vmax, vmin, exceed : ndarray, shape (V,)
    """
    totals = empty_totals(plan["V"])
    q = min(chunk, len(X32))
    buf = np.empty((q, plan["vertex_block"]), dtype=np.float32)
    rho = np.empty(len(X32))
    kernel, fused, _ = worker_library(plan)
    work = fused_work(fused, q, 3 * plan_g(plan)) if uses_fused(plan, fused) else None
    for s in range(0, len(X32), chunk):
        rho[s:s + chunk] = rho_of_blocks(plan, X32[s:s + chunk], totals, buf, kernel=kernel, fused=fused, work=work)
    return (rho, *totals)
