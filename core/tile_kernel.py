"""Exact reductions of deviation tiles — self-contained (numpy and scipy only).

Workers of a Dask cluster receive this module by value (:mod:`core.distributed`), so they need
neither this package nor its import name; a local run calls the same functions from its threads.
Everything here is order-free: max, min and integer counts.

A *plan* is a plain dict: ``V``, ``blocks`` [(lo, hi)], ``A_blocks`` (float32 (3g, hi - lo) arrays
or sparse), ``block_req`` [bool], ``req`` (V,) bool, ``ratio`` (V,) float32 (``upper / -lower``),
``symmetric`` (bool), ``vertex_block`` (int).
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
    """Fold tile ``D`` (q, hi - lo) of block ``b`` into ``totals`` (vmax, vmin, exceed); ``pos`` /
    ``neg`` (q,), the largest ``d / upper`` and ``d / lower`` per sample, are updated."""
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


def rho_of_blocks(plan: dict, X: np.ndarray, totals, buf: np.ndarray, first: int = 0, step: int = 1) -> np.ndarray:
    """rho (q,) of samples ``X`` over the blocks first, first + step, ... (folded into ``totals``)."""
    pos = np.full(len(X), -np.inf, dtype=np.float32)
    neg = np.full(len(X), -np.inf, dtype=np.float32)
    for b in range(first, len(plan["blocks"]), step):
        fold(plan, tile(plan, b, X, buf), b, totals, pos, neg)
    return np.maximum(pos, neg)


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
    for s in range(0, len(X32), chunk):
        rho[s:s + chunk] = rho_of_blocks(plan, X32[s:s + chunk], totals, buf)
    return (rho, *totals)
