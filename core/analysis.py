"""Streaming Monte Carlo conformance analysis of variant parts.

For Q displacement sets drawn by a :class:`~core.sampling.Sampler`, the normal
deviations ``d = A dP`` (V per sample) are computed tile by tile — a block of
vertices times a chunk of samples — and reduced at once, so memory stays flat
in Q and no (Q, V) array ever exists. Per sample: ``rho_q``, the largest
deviation relative to its limit (``d/upper`` on the positive side,
``d/lower`` on the negative side; ``max |d| / t`` for symmetric limits), and
conformance ``rho_q <= 1``. Per vertex: mean, standard deviation (from the
exact second moments of the samples), min, max, exceedance probability, Cp
and Cpk. Per control point: its share of each vertex's variance.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy import stats

from .tolerance import deformation_matrix

__all__ = ["MonteCarloResult", "monte_carlo", "clopper_pearson", "variance_shares", "row_shares",
           "calibration_factor", "riskiest_vertices"]


def clopper_pearson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Exact binomial confidence interval for a proportion k / n."""
    if n <= 0:
        return (0.0, 1.0)
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(stats.beta.ppf(a / 2, k, n - k + 1))
    hi = 1.0 if k == n else float(stats.beta.ppf(1 - a / 2, k + 1, n - k))
    return lo, hi


@dataclass
class MonteCarloResult:
    """Results of :func:`monte_carlo`.

    Attributes
    ----------
    rho : ndarray, shape (Q,)
        Largest deviation over its limit per sample (<= 1 conforms).
    displacements : ndarray, shape (K, g, 3)
        The first K samples, kept (mm).
    dev_mean, dev_std, dev_min, dev_max : ndarray, shape (V,)
        Per-vertex statistics of the normal deviation, mm.
    exceed_prob : ndarray, shape (V,)
        Share of samples outside the limits at the vertex (NaN: not required).
    cp, cpk : ndarray, shape (V,)
        Process capability ``(U - L) / 6 sigma`` and
        ``min(U - mean, mean - L) / 3 sigma`` (NaN: not required).
    mean_x : ndarray, shape (3g,)
    cov_x : ndarray, shape (3g, 3g)
        Sample mean and covariance of the flattened displacements (J-major).
    seconds : float
    measure_values : ndarray, shape (Q, M)
        ``measure_rows . dP`` per sample (change of each measure, mm).
    """

    rho: np.ndarray
    displacements: np.ndarray
    dev_mean: np.ndarray
    dev_std: np.ndarray
    dev_min: np.ndarray
    dev_max: np.ndarray
    exceed_prob: np.ndarray
    cp: np.ndarray
    cpk: np.ndarray
    mean_x: np.ndarray
    cov_x: np.ndarray
    seconds: float = 0.0
    measure_values: np.ndarray | None = None
    statistics: str = "monte_carlo"           # "exact" once replaced by the closed form (core.exact)
    exceed_prob_sampled: np.ndarray | None = None
    exceed_check: dict | None = None

    def exceed_prob_se(self) -> np.ndarray:
        """Standard error of the sampled exceedance probability per vertex, sqrt(p (1 - p) / Q)."""
        p = self.exceed_prob if self.exceed_prob_sampled is None else self.exceed_prob_sampled
        return np.sqrt(np.clip(p * (1 - p), 0.0, None) / max(self.n_samples, 1))

    def use_exact(self, exact: dict, check: dict) -> None:
        """Replace the per-vertex estimates by their closed forms; keep the sampled exceedance."""
        self.exceed_prob_sampled = self.exceed_prob
        self.dev_mean, self.dev_std = exact["dev_mean"], exact["dev_std"]
        self.exceed_prob, self.cp, self.cpk = exact["exceed_prob"], exact["cp"], exact["cpk"]
        self.statistics, self.exceed_check = "exact", check

    @property
    def n_samples(self) -> int:
        return len(self.rho)

    @property
    def conform(self) -> np.ndarray:
        return self.rho <= 1.0

    @property
    def yield_(self) -> float:
        """Part-level yield: share of variant parts inside tolerance everywhere."""
        return float(np.mean(self.conform)) if len(self.rho) else float("nan")

    def yield_ci(self, confidence: float = 0.95) -> tuple[float, float]:
        """Clopper-Pearson interval of the part-level yield."""
        return clopper_pearson(int(self.conform.sum()), len(self.rho), confidence)


def monte_carlo(W, normals, limits, sampler, samples: int, keep: int = 0, chunk: int = 1024,
                vertex_block: int = 2048, progress=None, reference=None, points=None,
                measure_rows=None) -> MonteCarloResult:
    """Draw ``samples`` variants and analyse their conformance, streaming.

    Parameters
    ----------
    W : ndarray or sparse, shape (V, g)
        Envelope weights of the vertices.
    normals : ndarray, shape (V, 3)
        Unit normals.
    limits : core.tolerance.Limits
        Resolved limits on the V vertices.
    sampler : core.sampling.Sampler
        Continues its stream; same seed, same result.
    samples : int
        Q, number of variants analysed (>= 1).
    keep : int
        K, number of leading variants whose displacements are returned.
    chunk, vertex_block : int
        Tile size (samples x vertices). Results do not depend on them.
    progress : callable(fraction), optional
    reference : core.reference.Reference, optional
        How deviations are measured (default nominal). The projection is applied
        once to each block of the deviation matrix, never per sample.
    points : ndarray, shape (V, 3)
        The vertices, mm (needed by a best-fit or locator reference).
    measure_rows : ndarray, shape (M, g, 3), optional
        Measures as linear maps of the control moves; their values per sample
        are returned in ``measure_values`` (Q, M).

    Returns
    -------
    MonteCarloResult
    """
    t0 = time.perf_counter()
    Q = int(samples)
    if Q < 1:
        raise ValueError(f"samples must be >= 1, got {samples}")
    keep = int(keep)
    if not 0 <= keep <= Q:
        raise ValueError(f"variants kept ({keep}) must lie between 0 and the samples ({Q})")
    chunk, vertex_block = max(1, int(chunk)), max(1, int(vertex_block))
    V, g = W.shape
    N = np.asarray(normals, dtype=float)
    req = limits.required
    upper = np.where(req, limits.upper, 1.0)
    lower = np.where(req, limits.lower, -1.0)
    scale = 1.0 / upper                       # D = d / upper
    neg_ratio = upper / -lower                # -D * ratio = d / lower  (1 when symmetric)
    symmetric = bool(np.allclose(neg_ratio, 1.0, rtol=0, atol=1e-12))
    blocks = [(lo, min(V, lo + vertex_block)) for lo in range(0, V, vertex_block)]
    # Tiles are (samples, vertices): both reductions then run on contiguous rows
    # or columns at full SIMD speed. Blocks of (diag(scale) A)^T, float32.
    ref = None if reference is None or reference.is_nominal else reference
    if ref is not None and points is None:
        raise ValueError("a best-fit or locator reference needs the vertices (points)")
    A_blocks = [_scaled_block_T(W, N, scale, lo, hi, ref, points) for lo, hi in blocks]
    Bm = None if measure_rows is None or not len(measure_rows) else \
        np.asarray(measure_rows, dtype=float).reshape(len(measure_rows), -1)
    mvals = np.empty((Q, 0 if Bm is None else len(Bm)))
    reducer = _TileReducer(V, blocks, req, neg_ratio, symmetric)
    rho = np.empty(Q)
    kept = np.empty((keep, g, 3))
    s1 = np.zeros(3 * g)
    s2 = np.zeros((3 * g, 3 * g))
    # Two tile buffers: while a worker thread reduces one tile, the next tile's
    # product runs (numpy releases the GIL in both), hiding most reduction time.
    bufs = [np.empty((chunk, vertex_block), dtype=np.float32) for _ in range(2)]
    pending = [None, None]
    done = 0
    with ThreadPoolExecutor(max_workers=1) as pool:
        while done < Q:
            q = min(chunk, Q - done)
            X = sampler.view(q) if hasattr(sampler, "view") else sampler.draw(q)     # read only
            if done < keep:
                n_keep = min(keep - done, q)
                kept[done:done + n_keep] = X[:n_keep]
            Xf = X.reshape(q, 3 * g)
            if Bm is not None:
                mvals[done:done + q] = Xf @ Bm.T
            s1 += Xf.sum(axis=0)
            s2 += Xf.T @ Xf
            X32 = Xf.astype(np.float32)
            reducer.start_chunk(q)
            for b, (lo, hi) in enumerate(blocks):
                slot = b % 2
                if pending[slot] is not None:
                    pending[slot].result()
                D = bufs[slot][:q, : hi - lo]
                if sp.issparse(A_blocks[b]):
                    D[...] = (A_blocks[b].T @ X32.T).T
                else:
                    np.matmul(X32, A_blocks[b], out=D)
                pending[slot] = pool.submit(reducer.reduce, D, b)
            for slot in range(2):
                if pending[slot] is not None:
                    pending[slot].result()
                    pending[slot] = None
            rho[done:done + q] = reducer.chunk_rho()
            done += q
            if progress is not None:
                progress(done / Q)
    vmax, vmin, exceed = reducer.vmax, reducer.vmin, reducer.exceed

    mean_x = s1 / Q
    cov_x = s2 / Q - np.outer(mean_x, mean_x)
    if Q > 1:
        cov_x *= Q / (Q - 1)
    dev_mean = _rowwise_mean(W, N, mean_x) if ref is None else np.concatenate(
        [np.einsum("sjc,jc->s", ref.rows(W[lo:hi], N[lo:hi], points[lo:hi], slice(lo, hi)), mean_x.reshape(-1, 3))
         for lo, hi in blocks])
    # a^T C a per vertex from the float32 blocks (relative precision ~1e-6).
    C32 = cov_x.astype(np.float32)
    dev_var = np.concatenate([_quadratic_T(Ab, C32) for Ab in A_blocks]) / scale**2
    dev_std = np.sqrt(np.maximum(dev_var, 0.0))
    dev_min = vmin.astype(float) / scale
    dev_max = vmax.astype(float) / scale
    with np.errstate(divide="ignore", invalid="ignore"):
        exceed_prob = np.where(req, exceed / Q, np.nan)
        cp = np.where(req, (limits.upper - limits.lower) / (6 * dev_std), np.nan)
        cpk = np.where(req, np.minimum(limits.upper - dev_mean, dev_mean - limits.lower) / (3 * dev_std), np.nan)
    return MonteCarloResult(rho, kept, dev_mean, dev_std, dev_min, dev_max, exceed_prob, cp, cpk,
                            mean_x, cov_x, time.perf_counter() - t0, mvals)


class _TileReducer:
    """Reductions of (samples, vertices) tiles of scaled deviations ``D = d / upper``.

    Keeps per-vertex max, min and exceedance counts, and per-sample largest
    positive (``d / upper``) and negative (``d / lower``) ratios of the
    current chunk of samples.
    """

    def __init__(self, V, blocks, required, neg_ratio, symmetric):
        self.blocks, self.req, self.symmetric = blocks, required, symmetric
        self.block_req = [bool(required[lo:hi].all()) for lo, hi in blocks]
        self.ratio = neg_ratio.astype(np.float32)
        self.vmax = np.full(V, -np.inf, dtype=np.float32)
        self.vmin = np.full(V, np.inf, dtype=np.float32)
        self.exceed = np.zeros(V, dtype=np.int64)

    def start_chunk(self, q):
        self.pos = np.full(q, -np.inf, dtype=np.float32)
        self.neg = np.full(q, -np.inf, dtype=np.float32)

    def chunk_rho(self):
        return np.maximum(self.pos, self.neg)

    def reduce(self, D, b):
        lo, hi = self.blocks[b]
        np.maximum(self.vmax[lo:hi], D.max(axis=0), out=self.vmax[lo:hi])
        np.minimum(self.vmin[lo:hi], D.min(axis=0), out=self.vmin[lo:hi])
        all_req = self.block_req[b]
        r_b = self.req[lo:hi]
        Dr = D if all_req else D[:, r_b]
        if Dr.shape[1] == 0:
            return
        row_pos = Dr.max(axis=1)
        if self.symmetric:
            row_neg = -Dr.min(axis=1)
        else:
            rb = self.ratio[lo:hi] if all_req else self.ratio[lo:hi][r_b]
            row_neg = (-Dr * rb).max(axis=1)
        np.maximum(self.pos, row_pos, out=self.pos)
        np.maximum(self.neg, row_neg, out=self.neg)
        # Only samples that leave the zone somewhere in this block can add
        # exceedances: count over those rows only (few, even when many fail).
        fail = np.flatnonzero((row_pos > 1) | (row_neg > 1))
        if len(fail):
            Dh = Dr[fail]
            out = (Dh > 1) | ((Dh < -1) if self.symmetric else (-Dh * rb > 1))
            counts = np.count_nonzero(out, axis=0)
            if all_req:
                self.exceed[lo:hi] += counts
            else:
                self.exceed[lo + np.flatnonzero(r_b)] += counts


def calibration_factor(rho, target_yield: float) -> float:
    """Scale alpha for all radii that makes the part-level yield ``target_yield``
    exactly on this sample set: d is linear in the radii, so scaling them by
    alpha scales every rho by alpha; alpha = 1 / rho_(k) with k = ceil(p Q)."""
    p = float(target_yield)
    if not 0 < p < 1:
        raise ValueError(f"target_yield must lie strictly between 0 and 1, got {target_yield}")
    rho = np.sort(np.asarray(rho, dtype=float))
    k = int(np.ceil(p * len(rho) - 1e-9))
    k = min(max(k, 1), len(rho))
    r_k = rho[k - 1]
    if not r_k > 0:
        raise ValueError("cannot calibrate: the variants do not deviate at all")
    return 1.0 / r_k


def variance_shares(W, normals, cov_x, vertices, reference=None, points=None) -> np.ndarray:
    """Share of each control point in the deviation variance at some vertices.

    With ``a_s`` the row of A at vertex s and ``C`` the displacement
    covariance, ``share_sJ = a_sJ . (C a_s)_J / (a_s^T C a_s)``; the shares
    sum to 1 over J (they are exact variance fractions for independent
    control points, covariance attributions otherwise).

    Returns
    -------
    ndarray, shape (len(vertices), g)
    """
    idx = np.asarray(vertices, dtype=np.int64)
    Wv = W[idx]
    Wv = Wv.toarray() if sp.issparse(Wv) else np.asarray(Wv)
    if reference is None or reference.is_nominal:
        A = (Wv[:, :, None] * np.asarray(normals)[idx][:, None, :]).reshape(len(idx), -1)
    else:
        A = reference.rows(Wv, np.asarray(normals)[idx], np.asarray(points)[idx], idx).reshape(len(idx), -1)
    return row_shares(A, cov_x)


def row_shares(A, cov_x) -> np.ndarray:
    """Share of each control point in the variance of ``A dP`` per row of A (k, 3g), shape (k, g)."""
    A = np.atleast_2d(A)
    CA = A @ cov_x
    per = (A * CA).reshape(len(A), -1, 3).sum(axis=2)
    total = per.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(total > 0, per / total, 0.0)


def riskiest_vertices(result: MonteCarloResult, limits, count: int = 10) -> np.ndarray:
    """Vertex indices, riskiest first: by exceedance probability, then by std / limit."""
    req = limits.required
    t = np.where(req, limits.t, np.inf)
    ex = np.where(req, result.exceed_prob, -1.0)
    rel = np.where(req, result.dev_std / t, -1.0)
    order = np.lexsort((-rel, -ex))
    return order[: min(count, int(req.sum()))]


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


def _rowwise_mean(W, N, mean_x):
    return np.einsum("vc,vc->v", np.asarray(W @ mean_x.reshape(-1, 3)), N)
