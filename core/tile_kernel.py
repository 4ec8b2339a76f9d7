"""Exact reductions of deviation tiles — self-contained (numpy and scipy only).

Workers of a Dask cluster receive this module by value (:mod:`core.distributed`), so they need
neither this package nor its import name; a local run calls the same functions from its threads.
Everything here is order-free: max, min and integer counts.

A *plan* is a plain dict: ``V``, ``blocks`` [(lo, hi)], ``A_blocks`` (float32 (3g, hi - lo) arrays
or sparse), ``block_req`` [bool], ``req`` (V,) bool, ``ratio`` (V,) float32 (``upper / -lower``),
``symmetric`` (bool), ``vertex_block`` (int), and for the compiled fold ``wpos``, ``wneg`` (V,)
float32 (1 and ``-ratio``, or -1 when symmetric, where required; 0 elsewhere), ``block_any`` [bool]
(any vertex required) and ``block_unit`` [bool] (all required and symmetric).

``kernel`` is the compiled one-pass fold (:func:`core.native.fold_kernel`) or None for numpy's four
passes; both give the same bits.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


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
                  kernel=None) -> np.ndarray:
    """rho (q,) of samples ``X`` over the blocks first, first + step, ... (folded into ``totals``)."""
    pos = np.full(len(X), -np.inf, dtype=np.float32)
    neg = np.full(len(X), -np.inf, dtype=np.float32)
    blocks = range(first, len(plan["blocks"]), step)
    if kernel is None:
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
    assert buf.dtype == pos.dtype == neg.dtype == vmax.dtype == vmin.dtype == np.float32 and buf.strides[1] == 4
    assert exceed.dtype == np.int64 and all(a.flags.c_contiguous for a in (vmax, vmin, exceed, pos, neg))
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


def worker_kernel():
    """The compiled fold where this process can load this package's (a worker on the machine of
    the run, or of the same installation), else None: numpy gives the same bits."""
    try:
        from core.native import fold_kernel
    except ImportError:
        return None
    return fold_kernel()


def worker_fold() -> str:
    """Which fold :func:`reduce_group` runs in this process (``native (...)`` or ``numpy (...)``)."""
    try:
        from core.native import describe
    except ImportError:
        return "numpy (this package is not importable here)"
    return describe()


def reduce_group(plan: dict, X32: np.ndarray, chunk: int):
    """One task: samples ``X32`` (n, 3g) float32, ``chunk`` at a time, in one thread.

    Returns
    -------
    rho : ndarray, shape (n,)
    vmax, vmin, exceed : ndarray, shape (V,)
    """
    totals = empty_totals(plan["V"])
    buf = np.empty((min(chunk, len(X32)), plan["vertex_block"]), dtype=np.float32)
    rho = np.empty(len(X32))
    kernel = worker_kernel()
    for s in range(0, len(X32), chunk):
        rho[s:s + chunk] = rho_of_blocks(plan, X32[s:s + chunk], totals, buf, kernel=kernel)
    return (rho, *totals)
