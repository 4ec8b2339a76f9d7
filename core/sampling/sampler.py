"""Stage II: control-point displacements inside the influence zones (paper section V).

Every method draws a standard normal 3-vector per control point and maps it
through the same chain, so that plain Monte Carlo and Sobol points differ only
in where the normals come from:

1. standard normals ``Z`` (Q, g, 3): from seeded PCG64 streams, one per block of
   ``BLOCK`` samples, each derived from the seed (``SeedSequence(seed,
   spawn_key=(b,))``), so sample i is the same whatever the chunking, the order
   of the chunks or the worker that draws them (``gaussian``, ``uniform``); or
   ``Phi^-1`` of scrambled Sobol points (``sobol``, scipy.stats.qmc, 3 dimensions
   per control point);
2. optionally correlated between control points (``Z_c <- L Z_c`` per coordinate, ``C = L L^T``, a squared-exponential
   kernel of the rest distance with ``correlation_length`` in mm);
3. per control point, the direction ``Z_J / |Z_J|`` (uniform on the sphere)
   and a radius from the quantile ``u = F_chi3(|Z_J|)``:

   * ``gaussian``: ``sigma_J Z_J`` with ``sigma_J = r_J / eta`` — exactly
     ``N(0, sigma_J^2 I_3)``; when truncated (worst-case zones), the Gaussian
     conditioned on the ball: without correlation by rejection (a point's
     ``Z_J`` with ``|Z_J| > eta`` is drawn again from its block's stream; at
     eta = 3, 2.9 % are), exact and at the cost of a plain normal draw (the compiled
     draw computes numpy's normals, tests and scales them as they are drawn, at most the cost of
     numpy's plain ``standard_normal`` of the same shape, :mod:`core.sampling.ziggurat`); with
     correlation and for Sobol points by the quantile ``sigma_J
     F_chi3^-1(u F_chi3(eta))``, which keeps the copula;
   * ``uniform``: ``r_J u^(1/3)``, uniform in the ball.

Without correlation the control points are independent; with it, the
marginal of each point is unchanged (a Gaussian copula), so truncated
samples still stay inside their balls. Displacements are proportional to the
radii, which is what makes calibration by scaling exact.
"""

from __future__ import annotations

import warnings

import numpy as np
from scipy import special, stats
from scipy.stats import qmc

from ..geometry.mesh import squared_norms

__all__ = ["Sampler", "correlation_matrix", "chi3_cdf", "chi3_ppf", "METHODS", "DISTRIBUTIONS", "BLOCK", "block_size"]

METHODS = ("gaussian", "uniform", "sobol")
#: Samples per random stream (at most; fewer for large nets, so that a block stays a few MB):
#: sample i comes from stream i // block_size(g) of the seed.
BLOCK = 1024


def block_size(g: int) -> int:
    """Samples per stream for ``g`` control points: BLOCK, or a smaller power of two above 250k numbers."""
    return int(max(64, min(BLOCK, 2 ** int(np.log2(max(1, 262144 // max(int(g), 1)))))))
DISTRIBUTIONS = ("gaussian", "uniform")
_EPS = 1e-12
_SQRT_2_PI = np.sqrt(2.0 / np.pi)


def chi3_cdf(x):
    """CDF of the chi distribution with 3 degrees of freedom (the length of a
    standard 3-D normal vector), closed form."""
    x = np.asarray(x, dtype=float)
    return special.erf(x / np.sqrt(2.0)) - _SQRT_2_PI * x * np.exp(-0.5 * x * x)


def chi3_ppf(p, upper, x0=None, iterations=60):
    """Inverse of :func:`chi3_cdf` for ``p <= chi3_cdf(upper)``: safeguarded Newton."""
    p = np.asarray(p, dtype=float)
    lo = np.zeros_like(p)
    hi = np.full_like(p, float(upper))
    x = np.clip(np.full_like(p, 1.5) if x0 is None else np.asarray(x0, dtype=float), 0.0, upper)
    for _ in range(iterations):
        f = chi3_cdf(x) - p
        lo = np.where(f < 0, x, lo)
        hi = np.where(f >= 0, x, hi)
        dens = _SQRT_2_PI * x * x * np.exp(-0.5 * x * x)
        with np.errstate(divide="ignore", invalid="ignore"):
            step = x - f / dens
        bad = ~np.isfinite(step) | (step < lo) | (step > hi)
        new = np.where(bad, 0.5 * (lo + hi), step)
        done = np.max(np.abs(new - x), initial=0.0) < 1e-12
        x = new
        if done:
            break
    return x


def correlation_matrix(control_points, length) -> np.ndarray | None:
    """Squared-exponential correlation between control points.

    Parameters
    ----------
    control_points : ndarray, shape (g, 3)
        Rest positions, mm.
    length : float
        Correlation length, mm; 0 means independent (returns ``None``).

    Returns
    -------
    ndarray, shape (g, g) or None
        ``C_JK = exp(-(|P_J - P_K| / length)^2)``.
    """
    length = float(length)
    if not np.isfinite(length) or length < 0:
        raise ValueError(f"correlation_length must be a number >= 0 mm, got {length}")
    if length == 0:
        return None
    P = np.asarray(control_points, dtype=float)
    d2 = np.sum((P[:, None, :] - P[None, :, :]) ** 2, axis=-1)
    return np.exp(-d2 / length**2)


class Sampler:
    """A reproducible stream of control-point displacements.

    Parameters
    ----------
    radii : array_like, shape (g,)
        Ball radii, mm (0 = frozen).
    eta : float
        Reliability coefficient: Gaussian sigma = r / eta.
    method : {"gaussian", "uniform", "sobol"}
        Where the uniforms come from and, for the first two, the distribution.
    distribution : {"gaussian", "uniform"}, optional
        Distribution for ``sobol`` (default ``gaussian``); must match the
        method otherwise.
    truncate : bool
        Condition the Gaussian on the ball (worst-case zones: every variant
        conforms). Ignored for the uniform distribution.
    seed : int
        Same seed, same variants.
    correlation : ndarray, shape (g, g), optional
        Correlation matrix between control points (see :func:`correlation_matrix`).

    Notes
    -----
    :meth:`draw` continues the stream: ``draw(a)`` then ``draw(b)`` gives the
    same displacements as ``draw(a + b)``, so chunking never changes results;
    :meth:`block` gives block b alone (a worker can draw its chunk).
    """

    def __init__(self, radii, eta=3.0, method="gaussian", distribution=None, truncate=True,
                 seed=0, correlation=None):
        self.radii = np.asarray(radii, dtype=float).ravel()
        if np.any(~np.isfinite(self.radii)) or np.any(self.radii < 0):
            raise ValueError("radii must be finite and >= 0 mm")
        if method not in METHODS:
            raise ValueError(f"unknown sampling method {method!r}; valid: {', '.join(METHODS)}")
        if distribution is None:
            distribution = "uniform" if method == "uniform" else "gaussian"
        if distribution not in DISTRIBUTIONS:
            raise ValueError(f"unknown distribution {distribution!r}; valid: {', '.join(DISTRIBUTIONS)}")
        if method != "sobol" and distribution != method:
            raise ValueError(f"method {method!r} samples its own distribution; "
                             f"use method='sobol' with distribution={distribution!r}")
        self.eta = float(eta)
        if not np.isfinite(self.eta) or self.eta <= 0:
            raise ValueError(f"eta must be > 0, got {eta}")
        self.method, self.distribution, self.truncate = method, distribution, bool(truncate)
        self.seed = int(seed)
        g = len(self.radii)
        self.g = g
        self._L = None
        if correlation is not None:
            C = np.asarray(correlation, dtype=float)
            if C.shape != (g, g):
                raise ValueError(f"correlation must have shape ({g}, {g}), got {C.shape}")
            vals, vecs = np.linalg.eigh(0.5 * (C + C.T))
            if vals.min() < -1e-8 * max(1.0, vals.max()):
                raise ValueError("correlation matrix is not positive semi-definite")
            L = vecs * np.sqrt(np.clip(vals, 0.0, None))
            # Renormalize so every control point keeps a unit-variance marginal.
            L /= np.sqrt(np.sum(L**2, axis=1, keepdims=True))
            self._L = L
        if method == "sobol":
            self._engine = qmc.Sobol(d=3 * g, scramble=True, seed=self.seed)
        self._cache = (-1, None)        # (block index, its displacements)
        self._sigma3 = self._idx = None  # the compiled rejection's sigma per coordinate, index room
        self.block_size = block_size(g)
        # Rejection for the truncated Gaussian while it accepts often (chi3 CDF at eta; 0.97 at 3).
        self._reject = self._L is None and self.distribution == "gaussian" and self.truncate and \
            float(chi3_cdf(self.eta)) > 0.2
        self.drawn = 0

    @property
    def effective_correlation(self) -> np.ndarray | None:
        """The correlation the samples have between control points, ``L L^T`` (unit diagonal), or None."""
        return None if self._L is None else self._L @ self._L.T

    @property
    def sigma(self) -> np.ndarray:
        """Gaussian sigma per control point, r / eta, shape (g,), mm."""
        return self.radii / self.eta

    def uniforms(self, q: int) -> np.ndarray:
        """Next ``q`` uniform triples of the Sobol sequence, shape (q, g, 3)."""
        with warnings.catch_warnings():
            # Sobol balance is best at powers of two; any q keeps the stream valid.
            warnings.simplefilter("ignore", UserWarning)
            U = self._engine.random(q)
        return U.reshape(q, self.g, 3)

    def stream(self, b: int) -> np.random.Generator:
        """The random stream of block ``b`` (samples ``b * block_size`` .. ``(b + 1) * block_size - 1``)."""
        return np.random.Generator(np.random.PCG64(np.random.SeedSequence(self.seed, spawn_key=(int(b),))))

    def block(self, b: int, out: np.ndarray | None = None) -> np.ndarray:
        """Displacements (block_size, g, 3) of block ``b``, mm (pseudo-random methods); written into
        ``out`` (C-contiguous float64 of that shape) where given and the sampler truncates by rejection."""
        if self.method == "sobol":
            raise ValueError("Sobol points are one sequence: draw them in order")
        rng = self.stream(b)
        shape = (self.block_size, self.g, 3)
        if self._reject:
            return self._truncated(rng, np.empty(shape) if out is None else out)
        Z = rng.standard_normal(shape)
        if self._L is not None:
            Z = np.einsum("jk,qkc->qjc", self._L, Z)
        return self._shape(Z)

    def _truncated(self, rng, Z: np.ndarray) -> np.ndarray:
        """A block of the truncated Gaussian drawn into ``Z`` (C-contiguous (n, g, 3)) by exact
        rejection: standard normals, then each point whose ``|Z_J|`` leaves the ball is drawn again
        from the block's own stream (deterministic for the block, about 3 % of draws at eta = 3), and
        every point is scaled by its sigma.

        Two paths give the same bits: numpy's draw and the compiled passes over it
        (``pse_reject_scale``, ``pse_reject_replace``), or numpy alone.
        """
        from .. import native

        limit = self.eta ** 2
        lib = native.reject_kernel()
        if lib is None:
            rng.standard_normal(out=Z)
            points = Z.reshape(-1, 3)                   # point q g + j of the block
            idx = np.flatnonzero(squared_norms(Z) > limit)
            while len(idx):
                new = rng.standard_normal((len(idx), 3))
                points[idx] = new
                idx = idx[squared_norms(new) > limit]
            Z *= self.sigma[None, :, None]
            return Z
        if self._sigma3 is None:
            self._sigma3 = np.ascontiguousarray(np.repeat(self.sigma, 3))
        points = Z.shape[0] * self.g
        if self._idx is None or len(self._idx) < points:
            self._idx = np.empty(points, dtype=np.int64)
        sigma3, idx = self._sigma3, self._idx
        rng.standard_normal(out=Z)
        count = lib.scale(Z, sigma3, limit, idx)
        while count:
            count = lib.replace(count, idx, rng.standard_normal((count, 3)), Z, sigma3, limit)
        return Z

    def draw(self, q: int) -> np.ndarray:
        """Next ``q`` displacement sets, shape (q, g, 3), mm (an array of your own)."""
        X = self.view(q)
        return X.copy() if not X.flags.writeable else X

    def view(self, q: int) -> np.ndarray:
        """As :meth:`draw`, but read-only where the samples lie in one block (no copy: the Monte Carlo's
        chunks)."""
        q = int(q)
        if q < 0:
            raise ValueError("number of samples must be >= 0")
        if self.method == "sobol":
            Z = stats.norm.ppf(np.clip(self.uniforms(q), _EPS, 1 - _EPS))
            if self._L is not None:
                Z = np.einsum("jk,qkc->qjc", self._L, Z)
            self.drawn += q
            return self._shape(Z)
        b, start = divmod(self.drawn, self.block_size)
        if start + q <= self.block_size:            # inside one block: a read-only view of it
            if self._cache[0] != b:
                self._cache = (b, self.block(b))
                self._cache[1].flags.writeable = False
            self.drawn += q
            return self._cache[1][start:start + q]
        out = np.empty((q, self.g, 3))
        done = 0
        while done < q:
            i = self.drawn + done
            b, start = divmod(i, self.block_size)
            if self._reject and start == 0 and q - done >= self.block_size and self._cache[0] != b:
                self.block(b, out=out[done:done + self.block_size])     # a whole block: no copy
                done += self.block_size
                continue
            if self._cache[0] != b:
                self._cache = (b, self.block(b))
                self._cache[1].flags.writeable = False
            take = min(q - done, self.block_size - start)
            out[done:done + take] = self._cache[1][start:start + take]
            done += take
        self.drawn += q
        return out

    def _shape(self, Z) -> np.ndarray:
        """Displacements from (possibly correlated) standard normals Z (q, g, 3)."""
        r = self.radii[None, :, None]
        if self.distribution == "gaussian" and not self.truncate:
            return Z * (self.sigma[None, :, None])
        rho = np.linalg.norm(Z, axis=2, keepdims=True)
        direction = Z / np.maximum(rho, 1e-300)
        u = chi3_cdf(rho)
        if self.distribution == "uniform":
            radius = r * np.cbrt(u)
        else:
            # Same quantile of the Gaussian conditioned on |Z| <= eta.
            radius = self.sigma[None, :, None] * chi3_ppf(u * chi3_cdf(self.eta), self.eta,
                                                          x0=np.minimum(rho, self.eta))
        return direction * radius

    @property
    def path(self) -> str:
        """Which code draws the samples, for the study's record (``compute.sampling``)."""
        from .. import native
        if not self._reject:
            return "numpy"
        if native.reject_kernel() is None:
            return "numpy (rejection)"
        return "numpy's draw, then the compiled rejection passes (pse_reject_scale)"

    def describe(self) -> str:
        base = {"gaussian": f"Gaussian sigma = r/{self.eta:g}", "uniform": "uniform in the ball"}[self.distribution]
        if self.distribution == "gaussian":
            base += ", truncated to the ball" if self.truncate else ", not truncated"
        src = "scrambled Sobol points" if self.method == "sobol" else \
            f"pseudo-random (PCG64, one stream per {self.block_size} samples)"
        corr = ", spatially correlated" if self._L is not None else ""
        return f"{base}; {src}, seed {self.seed}{corr}"
