"""One-dimensional bases of the envelope and their tensor product.

Every basis here is a clamped B-spline (:meth:`scipy.interpolate.BSpline.design_matrix`):

* Bernstein polynomials of degree ``count - 1`` are a clamped B-spline with a
  single span (knots ``[0]*(p+1) + [1]*(p+1)``), evaluated in closed form, and
  their dense tensor product (the Bezier W) is built a block of points at a time;
* clamped B-splines of a chosen degree with uniform or given knots;
* NURBS: B-splines with one weight per control point, rational basis
  ``R_J = w_J N_J / sum_K w_K N_K`` (formed on the tensor product, because
  control weights need not be separable).

All are partitions of unity with non-negative values on ``[0, 1]``.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from math import comb

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline

from .. import native
from ..runtime import threads

__all__ = [
    "Basis1D",
    "bernstein",
    "bspline",
    "tensor_weights",
]

BASES = ("bezier", "bspline", "nurbs")


@dataclass(frozen=True)
class Basis1D:
    """A clamped B-spline basis on ``[0, 1]`` with ``count`` functions.

    Attributes
    ----------
    count : int
        Number of basis functions (control points along this axis), >= 2.
    degree : int
        Polynomial degree, ``1 <= degree <= count - 1``.
    knots : ndarray, shape (count + degree + 1,)
        Full clamped knot vector on ``[0, 1]``.
    """

    count: int
    degree: int
    knots: np.ndarray

    @property
    def is_local(self) -> bool:
        """True when a function is zero on part of ``[0, 1]`` (degree < count - 1)."""
        return self.degree < self.count - 1

    def greville(self) -> np.ndarray:
        """Greville abscissae, shape (count,).

        Placing the control points at these parameters gives linear precision:
        the undeformed control net reproduces the identity map.
        """
        t, p = self.knots, self.degree
        idx = np.arange(self.count)[:, None] + np.arange(1, p + 1)[None, :]
        return t[idx].mean(axis=1)

    def evaluate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Values of the non-zero basis functions at ``x``.

        Parameters
        ----------
        x : ndarray, shape (N,)
            Parameters in ``[0, 1]``.

        Returns
        -------
        values : ndarray, shape (N, degree + 1)
        columns : ndarray of int, shape (N, degree + 1)
            Index of the basis function of each value.
        """
        x = np.ascontiguousarray(x, dtype=float)
        n_cols = self.degree + 1
        if x.size == 0:
            return np.zeros((0, n_cols)), np.zeros((0, n_cols), dtype=np.int64)
        if self.count == n_cols:                 # one span: the Bernstein polynomials
            columns = np.broadcast_to(np.arange(n_cols, dtype=np.int64), (x.size, n_cols))
            return _bernstein_values(x, self.degree), columns
        design = BSpline.design_matrix(x, self.knots, self.degree)
        values = np.asarray(design.data, dtype=float).reshape(x.size, n_cols)
        columns = np.asarray(design.indices, dtype=np.int64).reshape(x.size, n_cols)
        return values, columns

    def matrix(self, x: np.ndarray) -> np.ndarray:
        """Dense basis matrix, shape (N, count)."""
        values, columns = self.evaluate(x)
        out = np.zeros((len(values), self.count))
        np.put_along_axis(out, columns, values, axis=1)
        return out


def _bernstein_rows(x: np.ndarray, p: int) -> np.ndarray:
    """Bernstein polynomials of degree ``p`` at ``x`` (N,) in [0, 1], shape (p + 1, N):
    ``C(p, i) x^i (1 - x)^(p - i)`` from the running powers (rows: every pass runs on contiguous
    memory)."""
    up = np.empty((p + 1, x.size))
    down = np.empty((p + 1, x.size))
    up[0] = down[p] = 1.0
    t = 1.0 - x
    for i in range(1, p + 1):
        np.multiply(up[i - 1], x, out=up[i])
        np.multiply(down[p - i + 1], t, out=down[p - i])
    up *= down
    up *= np.array([comb(p, i) for i in range(p + 1)], dtype=float)[:, None]
    return up


def _bernstein_values(x: np.ndarray, p: int) -> np.ndarray:
    """As :func:`_bernstein_rows`, shape (N, p + 1)."""
    return np.ascontiguousarray(_bernstein_rows(x, p).T)


#: Dense Bezier weight matrices from this size (bytes) have their pages touched in order first.
PREFAULT_BYTES = 2**29


def _bezier_weights(bases, uvw: np.ndarray) -> np.ndarray:
    """Dense W (N, g) of single-span (Bernstein) bases: the tensor product of the closed-form 1-D
    rows."""
    n = len(uvw)
    counts = [b.count for b in bases]
    g = counts[0] * counts[1] * counts[2]
    kernel = native.tensor_kernel()
    if kernel is not None:
        return _bezier_weights_native(kernel, bases, uvw, counts)
    W = np.empty((n, g))
    # A large W's fresh pages first touched by one sequential pass: touched block by block from the
    # loop below they cost 2-5x the whole build (measured: 100k points x g = 1000, 0.8 GB, the first
    # build in a process 1.0-2.3 s -> 0.4-0.6 s; 1M x 512, 4 GB, 5 -> 2.5 s). Where the memory is
    # not fresh (a repeated build) the pass costs 10-20 %, which below 512 MB outweighs the gain.
    if W.nbytes >= PREFAULT_BYTES:
        W.fill(0.0)
    # Long contiguous passes over a block of points as (g, points), written transposed; for a large
    # g a block small enough for that write to stay in cache (256 points at g = 512, measured). The
    # block's products go to buffers made once (fresh temporaries would be fresh pages every block).
    block = min(n, 16384 if g <= 128 else max(64, 2**17 // g))
    l, m, k = counts
    vw = np.empty((m, k, block))
    prod = np.empty((l, m * k, block))
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        b = hi - lo
        bu, bv, bw = (_bernstein_rows(np.ascontiguousarray(uvw[lo:hi, a]), base.degree) for a, base in enumerate(bases))
        np.multiply(bv[:, None, :], bw[None, :, :], out=vw[:, :, :b])
        np.multiply(bu[:, None, :], vw[:, :, :b].reshape(1, m * k, b), out=prod[:, :, :b])
        W[lo:hi] = prod[:, :, :b].reshape(g, b).T
    return W


def _bezier_weights_native(kernel, bases, uvw, counts) -> np.ndarray:
    """:func:`_bezier_weights` by the compiled kernel (core/native/basis.c): one sequential pass
    over W, the same bits, the points split between the engine's threads."""
    n = len(uvw)
    l, m, k = counts
    rows = [_bernstein_values(np.ascontiguousarray(uvw[:, a]), base.degree) for a, base in enumerate(bases)]
    W = np.empty((n, l * m * k))
    parts = max(1, min(threads.blas_threads() or 1, n * l * m * k // 2**20))   # a thread per million weights
    edges = np.linspace(0, n, parts + 1).astype(np.int64)
    work = np.empty((parts, m * k))

    def fill(t):
        kernel(int(edges[t]), int(edges[t + 1]), *rows, W, work[t])

    if parts == 1:
        fill(0)
    else:
        with ThreadPoolExecutor(parts) as pool:
            list(pool.map(fill, range(parts)))
    return W


def bernstein(count: int) -> Basis1D:
    """Bernstein basis of degree ``count - 1`` (a single-span clamped B-spline)."""
    count = check_count(count)
    p = count - 1
    knots = np.r_[np.zeros(p + 1), np.ones(p + 1)]
    return Basis1D(count, p, knots)


def bspline(count: int, degree: int, knots=None) -> Basis1D:
    """Clamped B-spline basis with ``count`` functions of the given degree.

    Parameters
    ----------
    count : int
        Number of functions, >= 2.
    degree : int
        Degree, ``1 <= degree <= count - 1``.
    knots : array_like, optional
        Either the interior knots, shape (count - degree - 1,), strictly
        inside ``(0, 1)``, or the full clamped vector, shape
        (count + degree + 1,). Default: uniform interior knots.
    """
    count = check_count(count)
    if isinstance(degree, (bool, np.bool_)) or int(degree) != degree:
        raise ValueError(f"degree must be an integer, got {degree!r}")
    degree = int(degree)
    if not 1 <= degree <= count - 1:
        raise ValueError(
            f"degree {degree} is not valid for {count} control points: "
            f"need 1 <= degree <= count - 1 = {count - 1}"
        )
    n_interior = count - degree - 1
    if knots is None:
        interior = np.linspace(0.0, 1.0, n_interior + 2)[1:-1]
    else:
        knots = np.asarray(knots, dtype=float).ravel()
        if not np.all(np.isfinite(knots)):
            raise ValueError("knots contain NaN or infinite values")
        if knots.size and np.any(np.diff(knots) < 0):
            raise ValueError(f"knots are not non-decreasing: {knots.tolist()}")
        if knots.size == count + degree + 1:
            if not (np.allclose(knots[: degree + 1], 0.0) and np.allclose(knots[-degree - 1 :], 1.0)):
                raise ValueError(
                    "a full knot vector must be clamped on [0, 1]: "
                    f"its first and last {degree + 1} knots must be 0 and 1"
                )
            interior = knots[degree + 1 : count]
        elif knots.size == n_interior:
            interior = knots
        else:
            raise ValueError(
                f"knots must hold {n_interior} interior knots or the full vector of "
                f"{count + degree + 1} for {count} control points of degree {degree}, "
                f"got {knots.size}"
            )
        if interior.size and (interior.min() <= 0.0 or interior.max() >= 1.0):
            raise ValueError("interior knots must lie strictly inside (0, 1)")
        # A knot repeated more than `degree` times would break the basis apart.
        if interior.size:
            _, mult = np.unique(interior, return_counts=True)
            if mult.max() > degree:
                raise ValueError(
                    f"an interior knot is repeated {mult.max()} times; at most degree = {degree}"
                )
    full = np.r_[np.zeros(degree + 1), interior, np.ones(degree + 1)]
    return Basis1D(count, degree, full)


#: The largest share of non-zero weights per row for which a local basis's W is sparse by default.
SPARSE_DENSITY = 0.25


def tensor_weights(
    bases: tuple[Basis1D, Basis1D, Basis1D],
    uvw: np.ndarray,
    control_weights: np.ndarray | None = None,
    sparse: bool | None = None,
):
    """Tensor-product weights of points with local coordinates ``uvw``.

    Parameters
    ----------
    bases : tuple of three Basis1D
        Bases along u, v, w with counts ``(l+1, m+1, n+1)``.
    uvw : ndarray, shape (N, 3)
        Local coordinates in ``[0, 1]``.
    control_weights : ndarray, shape (g,), optional
        Positive NURBS weights per control point (flat index J); ``None`` for
        the polynomial (non-rational) basis.
    sparse : bool, optional
        Return a ``scipy.sparse.csr_array``. Default: sparse when some basis is local
        (B-spline with interior knots) and at most :data:`SPARSE_DENSITY` of each row is non-zero.

    Returns
    -------
    W : ndarray or csr_array, shape (N, g)
        ``W[s, J]`` with ``J = (i*(m+1) + j)*(n+1) + k``; rows sum to 1.
    """
    uvw = np.asarray(uvw, dtype=float)
    n = len(uvw)
    counts = tuple(b.count for b in bases)
    g = counts[0] * counts[1] * counts[2]
    if control_weights is None and not sparse and all(b.count == b.degree + 1 for b in bases):
        return _bezier_weights(bases, uvw)
    (bu, cu), (bv, cv), (bw, cw) = (b.evaluate(uvw[:, a]) for a, b in enumerate(bases))
    # Outer product of the non-zero 1-D values per point: (N, pu+1, pv+1, pw+1).
    uv = (bu[:, :, None] * bv[:, None, :]).reshape(n, -1)
    vals = (uv[:, :, None] * bw[:, None, :]).reshape(n, -1)
    local = any(b.is_local for b in bases)
    if not local and control_weights is None and not sparse:
        # Single-span bases: every row holds all g functions, already in J order.
        return vals
    cols = ((cu[:, :, None, None] * counts[1] + cv[:, None, :, None]) * counts[2]
            + cw[:, None, None, :]).reshape(n, -1)
    if control_weights is not None:
        vals = vals * control_weights[cols]
        vals /= vals.sum(axis=1, keepdims=True)
    if sparse is None:
        # Sparse pays only where most weights are zero: at a share of non-zeros above
        # SPARSE_DENSITY (a local basis of few control points) dense products are several times faster.
        sparse = local and vals.shape[1] / g <= SPARSE_DENSITY
    if sparse:
        nnz = vals.shape[1]
        indptr = np.arange(0, n * nnz + 1, nnz, dtype=np.int64)
        W = sp.csr_array((vals.ravel(), cols.ravel(), indptr), shape=(n, g))
        W.sum_duplicates()
        return W
    if not local:
        return vals
    W = np.zeros((n, g))
    np.put_along_axis(W, cols, vals, axis=1)
    return W


def check_count(count) -> int:
    """A number of control points along one axis, checked: an integer of at least 2."""
    if isinstance(count, (bool, np.bool_)) or int(count) != count:
        raise ValueError(f"control point count must be an integer, got {count!r}")
    count = int(count)
    if count < 2:
        raise ValueError(f"each axis needs at least 2 control points, got {count}")
    return count
