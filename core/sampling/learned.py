"""Learning from a batch of measured parts (beyond the paper): the mean and covariance of the
control moves fitted to each part, its principal variation modes, and a sampler that draws new
variants from the learned distribution.

The fits are the unconstrained ones (:attr:`core.validation.fitting.FitResult.free_displacements`): the batch
says how the process varies, whether or not that stays inside the design's zones — the share of the
learned distribution outside the zones is the design warning.

Conventions: a displacement set dP (g, 3) flattens J-major (``vec[3 J + c]``, as
``MonteCarloResult.mean_x``); ``cov`` is (3g, 3g); each mode is a unit vector of length 3g shaped
(g, 3); ``explained`` is each mode's share of the total variance. With the part's weights the modes
are the principal components of its shape (``variances`` in mm^2 per vertex), which is what an
engineer sees; without, those of the control moves.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["LearnedModel", "learn", "LearnedSampler", "load_model", "outside_zones_share", "mode_deviation"]


@dataclass
class LearnedModel:
    """Mean (g, 3), covariance (3g, 3g), modes (k, g, 3) and their shares (k,) of a batch."""

    mean: np.ndarray
    cov: np.ndarray
    modes: np.ndarray
    explained: np.ndarray
    variances: np.ndarray         # (k,) the modes' variances: mm^2 per vertex (shape) or of the control moves
    parts: int

    def save(self, path) -> Path:
        np.savez_compressed(path, mean=self.mean, cov=self.cov, modes=self.modes, explained=self.explained,
                            variances=self.variances, parts=np.int64(self.parts))
        return Path(path)


def learn(displacements, weights=None, share: float = 0.999, max_modes: int = 12) -> LearnedModel:
    """Mean, covariance and principal modes of fitted control moves.

    Parameters
    ----------
    displacements : ndarray (n, g, 3)
        One fitted displacement set per measured part, mm.
    weights : ndarray or sparse (V, g), optional
        The part's weights W. Given, the modes are those of the part's *shape* (the principal
        components of the displacement field W dP over the vertices): control moves the part barely
        feels (far corners of the envelope) carry no variance, and ``explained`` is each mode's share
        of the shape variance. Without, the modes are those of the control moves themselves.
    share : float
        Keep the leading modes that together explain this share of the variance ...
    max_modes : int
        ... but at most this many (and at most n - 1).

    Raises
    ------
    ValueError
        Fewer than 2 parts, or non-finite displacements.
    """
    D = np.asarray(displacements, dtype=float)
    if D.ndim != 3 or D.shape[2] != 3:
        raise ValueError(f"displacements must be (n, g, 3), got {D.shape}")
    n, g, _ = D.shape
    if n < 2:
        raise ValueError(f"learning needs at least 2 measured parts, got {n}")
    if not np.all(np.isfinite(D)):
        raise ValueError("a fitted part has NaN or infinite displacements")
    X = D.reshape(n, 3 * g)
    mean = X.mean(axis=0)
    C = np.cov(X, rowvar=False, ddof=1)
    C = 0.5 * (C + C.T)
    if weights is None:
        vals, vecs = np.linalg.eigh(C)
        back = np.eye(3 * g)
    else:
        # Shape metric M = (W^T W) (x) I3: with M = R^T R, the shape covariance in an orthonormal basis
        # of the part's displacement fields is R C R^T; its eigenvectors w give control modes R^+ w.
        Wd = weights.toarray() if hasattr(weights, "toarray") else np.asarray(weights, dtype=float)
        G = Wd.T @ Wd / len(Wd)                               # per vertex: variances in mm^2
        gv, gq = np.linalg.eigh(0.5 * (G + G.T))
        keep = gv > 1e-10 * gv.max()
        R = (gq[:, keep] * np.sqrt(gv[keep])).T              # (r, g): G = R^T R on the kept range
        Rp = gq[:, keep] / np.sqrt(gv[keep])                  # (g, r): its pseudo-inverse
        R3, Rp3 = np.kron(R, np.eye(3)), np.kron(Rp, np.eye(3))
        vals, vecs = np.linalg.eigh(R3 @ C @ R3.T)
        back = Rp3
    order = np.argsort(vals)[::-1]
    vals, vecs = np.clip(vals[order], 0.0, None), vecs[:, order]
    total = float(vals.sum())
    if total <= 0:
        k = 0
    else:
        cum = np.cumsum(vals) / total
        k = int(min(np.searchsorted(cum, share) + 1, max_modes, n - 1, len(vals)))
    control = (back @ vecs[:, :k]).T                          # (k, 3g)
    control /= np.maximum(np.linalg.norm(control, axis=1, keepdims=True), 1e-300)
    modes = control.reshape(k, g, 3)
    for m in modes:                               # a deterministic sign: largest component positive
        flat = m.ravel()
        if flat[np.argmax(np.abs(flat))] < 0:
            m *= -1.0
    explained = vals[:k] / total if total > 0 else np.zeros(0)
    return LearnedModel(mean.reshape(g, 3), C, modes, explained, vals[:k], n)


def load_model(path, g: int) -> LearnedModel:
    """A learned model (``learn.npz``) for an envelope of ``g`` control points.

    Raises
    ------
    ValueError
        Missing file, missing arrays or another number of control points.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sampling.model: learned model not found: {path}")
    try:
        with np.load(path, allow_pickle=False) as d:
            arrays = {k: d[k] for k in ("mean", "cov", "modes", "explained")}
            variances = d["variances"] if "variances" in d.files else np.zeros(len(arrays["explained"]))
            parts = int(d["parts"]) if "parts" in d.files else 0
    except (KeyError, ValueError, OSError) as exc:
        raise ValueError(f"sampling.model: {path.name} is not a learned model (learn.npz): {exc}") from None
    if arrays["mean"].shape != (g, 3) or arrays["cov"].shape != (3 * g, 3 * g):
        raise ValueError(f"sampling.model: {path.name} was learned for {arrays['mean'].shape[0]} control points; "
                         f"this envelope has {g}")
    return LearnedModel(arrays["mean"], arrays["cov"], arrays["modes"], arrays["explained"], variances, parts)


class LearnedSampler:
    """Draws control moves from N(mean, cov) of a learned model (PCG64, seeded, a continuing stream)."""

    distribution = "learned"
    truncate = False

    def __init__(self, model: LearnedModel, seed: int = 0):
        self.mean = np.asarray(model.mean, dtype=float)
        self.g = self.mean.shape[0]
        vals, vecs = np.linalg.eigh(0.5 * (model.cov + model.cov.T))
        self._L = vecs * np.sqrt(np.clip(vals, 0.0, None))
        self.seed = int(seed)
        self._rng = np.random.Generator(np.random.PCG64(self.seed))
        self.drawn = 0

    def draw(self, q: int) -> np.ndarray:
        """Next ``q`` displacement sets, shape (q, g, 3), mm."""
        Z = self._rng.standard_normal((int(q), self._L.shape[1]))
        self.drawn += int(q)
        return self.mean[None] + (Z @ self._L.T).reshape(int(q), self.g, 3)

    def describe(self) -> str:
        return f"learned from measured parts (mean and covariance); pseudo-random (PCG64), seed {self.seed}"


def outside_zones_share(sampler, radii, q: int = 20000) -> float:
    """Share of the sampler's variants that move some control point beyond its zone (radius, mm)."""
    D = sampler.draw(q)
    return float(np.mean(np.any(np.linalg.norm(D, axis=2) > np.asarray(radii)[None, :] * (1 + 1e-9), axis=1)))


def mode_deviation(W, normals, mode, variance, sigmas: float = 3.0, reference=None, points=None) -> np.ndarray:
    """The deviation along the normal (V,) mm of a shape mode at ``sigmas`` standard deviations
    (``variance``: the mode's shape variance, mm^2 per vertex).

    ``reference`` (with the vertices ``points`` (V, 3)): measured as the study measures
    (restrained in its fixture, located, best fit); default the free deviation."""
    field = np.asarray(W @ mode)
    rms = float(np.sqrt(np.mean(np.sum(field ** 2, axis=1)))) or 1.0
    scale = sigmas * np.sqrt(max(float(variance), 0.0)) / rms
    if reference is not None and not reference.is_nominal:
        return reference.deviations(W, normals, points, scale * np.asarray(mode)[None])[:, 0]
    return scale * np.einsum("vc,vc->v", normals, field)
