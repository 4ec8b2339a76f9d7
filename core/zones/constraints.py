"""The constraints of the radii problem as an operator, and what is read off its solution.

:class:`Constraints` holds ``G = diag(scale) M[:, cols]`` without copying it (M is W or W o W over
the sample rows, dense or sparse); the solvers of :mod:`.solvers` ask it for products and for the
rows of their working sets. The sample rows, and the points that bind each control point's radius,
are chosen here too.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .solvers import dense, matvec


class Constraints:
    """The scaled constraint matrix ``G = diag(scale) M[:, cols]`` as an operator.

    ``M`` (m, g) is W or W o W over the sample rows (dense or sparse). Only
    the rows the solver asks for are ever formed densely.
    """

    def __init__(self, M, scale, cols):
        self.M, self.scale, self.cols = M, scale, np.asarray(cols)
        self.g = M.shape[1]
        self._colmax, self._colargmax = _column_max_argmax(M, scale)

    @property
    def shape(self):
        return (self.M.shape[0], len(self.cols))

    @property
    def column_max(self):
        return self._colmax[self.cols]

    @property
    def column_argmax(self):
        return self._colargmax[self.cols]

    def restrict(self, mask) -> "Constraints":
        out = object.__new__(Constraints)
        out.M, out.scale, out.g = self.M, self.scale, self.g
        out.cols = self.cols[mask]
        out._colmax, out._colargmax = self._colmax, self._colargmax
        return out

    def matvec(self, x) -> np.ndarray:
        full = np.zeros(self.g)
        full[self.cols] = x
        return matvec(self.M, full) * self.scale

    def rows(self, idx) -> np.ndarray:
        return dense(self.M[idx])[:, self.cols] * self.scale[idx, None]


def binding_by_utilization(W, radii, util, frozen, top=5):
    """Per control point, the vertices at their limit it influences most (correlated case)."""
    g = W.shape[1]
    binding = [np.zeros(0, dtype=np.int64) for _ in range(g)]
    active = np.flatnonzero(np.nan_to_num(util, nan=0.0) >= 1 - 1e-6)
    if not len(active):
        return binding
    Wa = dense(W[active]) * radii
    for J in np.flatnonzero(~frozen):
        nz = np.flatnonzero(Wa[:, J] > 0)
        binding[J] = active[nz[np.argsort(-Wa[nz, J], kind="stable")][:top]]
    return binding


def columns_of(M, cols):
    return sp.csr_array(M)[:, cols] if sp.issparse(M) else np.asarray(M)[:, cols]


# ---------------------------------------------------------------- helpers
def sample_rows(sample_points, required, V):
    req = np.flatnonzero(required)
    if sample_points is None:
        return req
    if np.ndim(sample_points) == 0:
        k = int(sample_points)
        if k <= 0:
            raise ValueError(f"sample_points must be > 0, got {k}")
        if k >= len(req):
            return req
        return req[np.unique(np.linspace(0, len(req) - 1, k).round().astype(np.int64))]
    idx = np.unique(np.asarray(sample_points, dtype=np.int64))
    if idx.size == 0 or idx.min() < 0 or idx.max() >= V:
        raise ValueError(f"sample point indices must lie in 0..{V - 1}")
    if not np.all(required[idx]):
        raise ValueError("some sample points are excluded from the tolerance requirement")
    return idx


def powered(M, p):
    if p == 1:
        return M
    return M.power(p) if sp.issparse(M) else M**p


def _column_max_argmax(M, scale, chunk=1024):
    """Per column, the largest scaled entry and its row, in row chunks (no full copy; small ones, as
    an argmax down the columns of a block is several times slower once it leaves the cache)."""
    m, g = M.shape
    best = np.zeros(g)
    arg = np.zeros(g, dtype=np.int64)
    for lo in range(0, m, chunk):
        block = dense(M[lo:lo + chunk]) * scale[lo:lo + chunk, None]
        i = np.argmax(block, axis=0)
        v = block[i, np.arange(g)]
        better = v > best
        best[better], arg[better] = v[better], i[better] + lo
    return best, arg


def binding_points(G, x, rows, info, free, g, top=5):
    """Per control point, the active sample points it influences, most binding first."""
    u = G.matvec(x)
    binding = [np.zeros(0, dtype=np.int64) for _ in range(g)]
    active = np.flatnonzero(u >= 1 - 1e-6)
    if len(active) == 0:
        return binding
    lam_full = np.zeros(G.shape[0])
    if len(info["lam_rows"]):
        lam_full[info["lam_rows"]] = info["lam"]
    # Rows with a multiplier first, then the tightest; a bounded number of them.
    order = np.lexsort((-u[active], -lam_full[active]))
    active = active[order[: 20 * G.shape[1] + 100]]
    Ga = G.rows(active)
    score = Ga * (lam_full[active][:, None] + 1e-12)
    for col, J in enumerate(free):
        nz = np.flatnonzero(Ga[:, col] > 0)
        if len(nz):
            order = nz[np.argsort(-score[nz, col], kind="stable")][:top]
            binding[J] = rows[active[order]]
    return binding
