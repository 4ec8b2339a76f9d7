"""The vertex side of the Monte Carlo: deviation tiles and their exact reductions.

A :class:`TilePlan` holds the scaled deviation matrix ``D = dP A^T / upper`` in float32 blocks of
vertices. :meth:`TilePlan.running` gives a reducer that takes a chunk of samples (q, 3g), multiplies
it tile by tile (samples x vertices) and folds each tile into :class:`Totals` at once — per-vertex
max, min and exceedance counts — and returns each sample's ``rho`` (largest deviation over its
limit). Every reduction is exact and order-free (:mod:`core.tile_kernel`), so a chunk's result does
not depend on which thread, process or machine computed it, nor on the order chunks are merged in
(:mod:`core.distributed` relies on this).
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from . import threads, tile_kernel
from .tolerance import deformation_matrix

__all__ = ["TilePlan", "Totals", "worker_count"]


@dataclass
class Totals:
    """Per-vertex reductions over the samples seen so far.

    Attributes
    ----------
    vmax, vmin : ndarray, shape (V,), float32
        Largest and smallest scaled deviation ``d / upper``.
    exceed : ndarray, shape (V,), int64
        Samples outside the limits at the vertex (0 where not required).
    """

    vmax: np.ndarray
    vmin: np.ndarray
    exceed: np.ndarray

    @classmethod
    def empty(cls, V: int) -> "Totals":
        return cls(*tile_kernel.empty_totals(V))

    def arrays(self):
        return self.vmax, self.vmin, self.exceed

    def merge(self, vmax, vmin, exceed) -> None:
        """Fold another chunk's totals in (exact, in any order)."""
        np.maximum(self.vmax, vmax, out=self.vmax)
        np.minimum(self.vmin, vmin, out=self.vmin)
        self.exceed += exceed


def worker_count(n_blocks: int) -> int:
    """Threads for the tiles: as many as BLAS may use (the user's thread limit), one per block at
    most; one without threadpoolctl (BLAS's own threads cannot then be held to one per worker)."""
    n = threads.blas_threads() or 1
    return max(1, min(int(n), n_blocks))


class TilePlan:
    """Scaled deviation blocks of one study's vertices and how to reduce their tiles.

    Parameters
    ----------
    W : ndarray or sparse, shape (V, g)
    normals : ndarray, shape (V, 3)
    limits : core.tolerance.Limits
    reference : core.reference.Reference, optional
        Non-nominal references project each block once.
    points : ndarray, shape (V, 3)
        The vertices, mm (a best-fit or locator reference needs them).
    vertex_block : int
        Vertices per tile (results do not depend on it).
    """

    def __init__(self, W, normals, limits, reference=None, points=None, vertex_block: int = 2048):
        V, g = W.shape
        self.V, self.g = V, g
        N = np.asarray(normals, dtype=float)
        req = np.asarray(limits.required, dtype=bool)
        upper = np.where(req, limits.upper, 1.0)
        lower = np.where(req, limits.lower, -1.0)
        self.scale = 1.0 / upper                         # D = d / upper
        neg_ratio = upper / -lower                       # -D * ratio = d / lower  (1 when symmetric)
        self.symmetric = bool(np.allclose(neg_ratio, 1.0, rtol=0, atol=1e-12))
        self.ratio = neg_ratio.astype(np.float32)
        self.req = req
        vertex_block = max(1, int(vertex_block))
        self.vertex_block = vertex_block
        self.blocks = [(lo, min(V, lo + vertex_block)) for lo in range(0, V, vertex_block)]
        self.block_req = [bool(req[lo:hi].all()) for lo, hi in self.blocks]
        ref = None if reference is None or reference.is_nominal else reference
        if ref is not None and points is None:
            raise ValueError("a best-fit or locator reference needs the vertices (points)")
        # Tiles are (samples, vertices): the reductions then run on contiguous rows or columns at
        # full SIMD speed. Blocks of (diag(scale) A)^T, float32.
        self.A_blocks = [_scaled_block_T(W, N, self.scale, lo, hi, ref, points) for lo, hi in self.blocks]
        #: What a worker needs (plain data, see :mod:`core.tile_kernel`).
        self.data = {"V": V, "blocks": self.blocks, "A_blocks": self.A_blocks, "block_req": self.block_req,
                     "req": self.req, "ratio": self.ratio, "symmetric": self.symmetric,
                     "vertex_block": vertex_block}

    @contextmanager
    def running(self, chunk: int = 1024, workers: int | None = None):
        """A reducer ``run(X32, totals) -> rho`` with its threads and tile buffers set up once.

        The samples are taken ``chunk`` at a time. Each worker thread owns every w-th vertex block:
        it multiplies its tile and reduces it while the tile is still in its core's cache (numpy
        releases the GIL in both); BLAS runs one thread per worker, so the cores share products and
        reductions alike.
        """
        chunk = max(1, int(chunk))
        n_blocks = len(self.blocks)
        workers = worker_count(n_blocks) if workers is None else max(1, min(int(workers), n_blocks))
        bufs = [np.empty((chunk, self.vertex_block), dtype=np.float32) for _ in range(workers)]

        data = self.data
        arrays = None

        def tiles(w, X):
            return tile_kernel.rho_of_blocks(data, X, arrays, bufs[w], first=w, step=workers)

        with ExitStack() as stack:
            pool = None
            if workers > 1:
                stack.enter_context(threads.limited(1))
                pool = stack.enter_context(ThreadPoolExecutor(max_workers=workers))

            def run(X32, totals):
                nonlocal arrays
                arrays = totals.arrays()
                rho = np.empty(len(X32))
                for s in range(0, len(X32), chunk):
                    X = X32[s:s + chunk]
                    parts = [tiles(0, X)] if pool is None else list(pool.map(lambda w: tiles(w, X), range(workers)))
                    rho[s:s + len(X)] = np.max(parts, axis=0)
                return rho

            yield run

    def variance(self, cov_x: np.ndarray) -> np.ndarray:
        """``a_v^T C a_v`` per vertex (V,), mm^2, from the float32 blocks (relative precision ~1e-6)."""
        C32 = cov_x.astype(np.float32)
        return np.concatenate([_quadratic_T(Ab, C32) for Ab in self.A_blocks]) / self.scale**2


def _scaled_block_T(W, N, scale, lo, hi, reference=None, points=None):
    """``(diag(scale) A)[lo:hi].T`` in float32, shape (3g, hi - lo); sparse if W is
    (dense with a best-fit or locator reference, whose rigid correction is global)."""
    if reference is not None:
        a = reference.rows(W[lo:hi], N[lo:hi], points[lo:hi], slice(lo, hi)).reshape(hi - lo, -1) * scale[lo:hi, None]
        return np.ascontiguousarray(a.T.astype(np.float32))
    Wb = W[lo:hi]
    Wb = sp.csr_array(sp.diags_array(scale[lo:hi]) @ Wb) if sp.issparse(Wb) else np.asarray(Wb) * scale[lo:hi, None]
    A = deformation_matrix(Wb, N[lo:hi], dtype=np.float32)
    return A.T.tocsr() if sp.issparse(A) else np.ascontiguousarray(A.T)


def _quadratic_T(At, C):
    """``a_s^T C a_s`` for the columns a_s of ``At`` (3g, n)."""
    if sp.issparse(At):
        At = At.toarray()
    return np.einsum("in,in->n", C @ At, At).astype(float)
