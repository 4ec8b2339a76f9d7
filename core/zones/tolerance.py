"""Form tolerance as deviation limits along the outward normal (paper eq. 4-6).

Convention (all lengths in mm): the deviation of a point is the signed
distance it moves along its unit outward normal, ``d_s = N_s . dx_s``. A point
conforms when ``lower_s <= d_s <= upper_s`` with ``lower_s <= 0 <= upper_s``.

* a bare number ``t`` (or a (V,) array) is a *symmetric limit*: ``|d| <= t``
  (this is how we read the paper's "1 mm form tolerance");
* ``Tolerance.profile(width)`` is an ISO 1101 profile-of-surface zone of total
  width ``width``, centred on the nominal surface: ``|d| <= width / 2``;
* ``Tolerance(lower, upper)`` gives unequal limits (e.g. -0.3 / +0.7 mm);
* per-point arrays give non-uniform zones (ASME Y14.5-2009);
* points can be excluded from the requirement (``required`` mask).

Influence zones are balls, which move a point both ways along its normal, so
the zone computation uses ``t_s = min(upper_s, -lower_s)`` — the tighter side.

The deformation matrix of eq. 6 has ``A[s, 3J + c] = W[s, J] N[s, c]`` so that
``d = A @ dP.ravel()`` for control displacements ``dP`` (g, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

__all__ = ["Tolerance", "Limits", "deformation_matrix", "unit_normals", "deviations"]


@dataclass(frozen=True)
class Limits:
    """Tolerance resolved on V points.

    Attributes
    ----------
    lower, upper : ndarray, shape (V,)
        Deviation limits, mm (``lower <= 0 <= upper``; +/-inf where not required).
    required : ndarray of bool, shape (V,)
        Points the requirement applies to.
    """

    lower: np.ndarray
    upper: np.ndarray
    required: np.ndarray

    @property
    def t(self) -> np.ndarray:
        """Symmetric half-width used for ball zones, ``min(upper, -lower)``, shape (V,), mm."""
        return np.minimum(self.upper, -self.lower)


class Tolerance:
    """Deviation limits along the outward normal, mm.

    Parameters
    ----------
    lower, upper : float or array_like, shape (V,)
        Limits of the deviation ``d``; ``lower <= 0 <= upper`` and
        ``upper - lower > 0``. A scalar applies to every point.
    required : array_like of bool, shape (V,), optional
        Points the requirement applies to (default: all).

    Examples
    --------
    >>> Tolerance.symmetric(1.0)        # |d| <= 1 mm
    >>> Tolerance.profile(2.0)          # ISO 1101 zone 2 mm wide: |d| <= 1 mm
    >>> Tolerance(-0.3, 0.7)            # unequal limits
    """

    def __init__(self, lower, upper, required=None):
        self.lower = _as_limit(lower, "lower")
        self.upper = _as_limit(upper, "upper")
        self.required = None if required is None else np.asarray(required, dtype=bool)
        if self.lower.ndim == 0 and self.upper.ndim == 0:
            _check_pair(self.lower, self.upper, np.ones((), bool))

    # -------------------------------------------------------------- builders
    @classmethod
    def symmetric(cls, limit, required=None) -> "Tolerance":
        """``|d| <= limit`` (scalar or per point), mm."""
        limit = _as_limit(limit, "limit")
        return cls(-limit, limit, required)

    @classmethod
    def profile(cls, width, required=None) -> "Tolerance":
        """ISO 1101 profile-of-surface zone of total ``width`` (mm): ``|d| <= width/2``."""
        width = _as_limit(width, "profile width")
        return cls(-0.5 * width, 0.5 * width, required)

    @classmethod
    def coerce(cls, tol) -> "Tolerance":
        """A Tolerance from a Tolerance, resolved Limits, a number or a (V,) array (symmetric)."""
        if isinstance(tol, Tolerance):
            return tol
        if isinstance(tol, Limits):
            # Points that are not required carry +/-inf limits; any finite value does there.
            return cls(np.where(tol.required, tol.lower, -1.0), np.where(tol.required, tol.upper, 1.0),
                       tol.required)
        return cls.symmetric(tol)

    # -------------------------------------------------------------- editing
    def with_region(self, mask, limit=None, lower=None, upper=None, n=None) -> "Tolerance":
        """A copy with other limits on the points of ``mask`` (a region / vertex group).

        Give ``limit`` (symmetric) or ``lower`` and ``upper``.
        """
        mask = np.asarray(mask, dtype=bool)
        n = len(mask) if n is None else n
        lim = self.resolve(n, check=False)
        if limit is not None:
            lower, upper = -float(limit), float(limit)
        if lower is None or upper is None:
            raise ValueError("a region needs 'limit', or both 'lower' and 'upper'")
        lo, up = lim.lower.copy(), lim.upper.copy()
        lo[mask], up[mask] = float(lower), float(upper)
        req = lim.required.copy()
        req[mask] = True
        return Tolerance(lo, up, req)

    def excluding(self, mask, n=None) -> "Tolerance":
        """A copy in which the points of ``mask`` carry no requirement."""
        mask = np.asarray(mask, dtype=bool)
        n = len(mask) if n is None else n
        lim = self.resolve(n, check=False)
        return Tolerance(lim.lower, lim.upper, lim.required & ~mask)

    # -------------------------------------------------------------- resolve
    def resolve(self, n: int, check: bool = True) -> Limits:
        """Limits on ``n`` points.

        Raises
        ------
        ValueError
            Wrong array length; NaN; a limit of the wrong sign (the nominal
            part itself would not conform: infeasible); a zero-width zone at a
            required point; no point required.
        """
        lo = _broadcast(self.lower, n, "lower")
        up = _broadcast(self.upper, n, "upper")
        req = np.ones(n, dtype=bool) if self.required is None else self.required
        if req.shape != (n,):
            raise ValueError(f"required mask has shape {req.shape}, expected ({n},)")
        if check:
            if not np.any(req):
                raise ValueError("no point is required to conform: the tolerance excludes every point")
            _check_pair(lo[req], up[req], None)
        lo = np.where(req, lo, -np.inf)
        up = np.where(req, up, np.inf)
        return Limits(lo, up, req.copy())

    def describe(self) -> str:
        """Short human-readable description, e.g. ``|d| <= 1 mm``."""
        if self.lower.ndim == 0 and self.upper.ndim == 0:
            if float(self.upper) == -float(self.lower):
                return f"|d| <= {float(self.upper):g} mm"
            return f"{float(self.lower):g} mm <= d <= {float(self.upper):g} mm"
        return "per-point limits"

    def __repr__(self) -> str:
        return f"Tolerance({self.describe()})"


def unit_normals(normals, n: int | None = None) -> np.ndarray:
    """Validate and normalize normals, shape (V, 3).

    Raises ``ValueError`` for a wrong shape, NaN, or zero-length normals (a
    deviation along no direction is undefined).
    """
    N = np.asarray(normals, dtype=float)
    if N.ndim != 2 or N.shape[1] != 3:
        raise ValueError(f"normals must have shape (V, 3), got {N.shape}")
    if n is not None and len(N) != n:
        raise ValueError(f"got {len(N)} normals for {n} points")
    if not np.all(np.isfinite(N)):
        raise ValueError("normals contain NaN or infinite values")
    length = np.linalg.norm(N, axis=1)
    zero = length < 1e-12
    if np.any(zero):
        raise ValueError(
            f"{int(zero.sum())} normals have zero length (first at point {int(np.argmax(zero))}); "
            "remove unreferenced vertices or degenerate faces, or exclude these points"
        )
    return N / length[:, None]


def deformation_matrix(W, normals, rows=None, dtype=np.float64):
    """Deformation matrix A of eq. 6, ``A[s, 3J + c] = W[s, J] N[s, c]``.

    Parameters
    ----------
    W : ndarray or sparse, shape (V, g)
        Envelope weights of the points.
    normals : ndarray, shape (V, 3)
        Unit normals.
    rows : array_like of int, optional
        Only these points (the solver or analysis never needs more).
    dtype : numpy dtype
        ``float32`` halves the memory of the Monte Carlo analysis.

    Returns
    -------
    ndarray or csr_array, shape (h, 3g)
        Sparse when W is sparse.
    """
    N = np.asarray(normals)
    if rows is not None:
        W = W[rows]
        N = N[rows]
    if sp.issparse(W):
        W = sp.csr_array(W)
        h, g = W.shape
        Wc = W.tocoo()
        r = np.repeat(Wc.row, 3)
        c = (3 * np.repeat(Wc.col, 3) + np.tile(np.arange(3), Wc.nnz))
        v = (Wc.data[:, None] * N[Wc.row]).ravel()
        return sp.csr_array((v.astype(dtype), (r, c)), shape=(h, 3 * g))
    W = np.asarray(W)
    return (W[:, :, None].astype(dtype) * N[:, None, :].astype(dtype)).reshape(len(W), -1)


def deviations(W, normals, displacements) -> np.ndarray:
    """Normal deviations ``d = A dP`` without forming A, shape (V,) or (V, Q), mm.

    ``displacements`` is (g, 3) for one variant or (Q, g, 3) for several.
    """
    dP = np.asarray(displacements, dtype=float)
    N = np.asarray(normals, dtype=float)
    if dP.ndim == 2:
        return np.einsum("vc,vc->v", W @ dP, N)
    # (V, g) @ (g, Q*3) -> (V, Q, 3)
    q = dP.shape[0]
    U = (W @ dP.transpose(1, 0, 2).reshape(dP.shape[1], -1)).reshape(-1, q, 3)
    return np.einsum("vqc,vc->vq", U, N)


def _as_limit(x, name) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number or an array of numbers, got {x!r}") from None
    if a.ndim > 1:
        raise ValueError(f"{name} must be a number or a (V,) array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or infinite values")
    return a


def _broadcast(a, n, name) -> np.ndarray:
    if a.ndim == 0:
        return np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name} limits have {a.shape[0]} values for {n} points")
    return a.astype(float)


def _check_pair(lo, up, _):
    lo, up = np.atleast_1d(lo), np.atleast_1d(up)
    if np.any(lo > 0):
        raise ValueError(
            f"infeasible tolerance: lower limit > 0 at {int(np.sum(lo > 0))} points "
            f"(max {lo.max():g} mm); the nominal part itself would not conform"
        )
    if np.any(up < 0):
        raise ValueError(
            f"infeasible tolerance: upper limit < 0 at {int(np.sum(up < 0))} points "
            f"(min {up.min():g} mm); the nominal part itself would not conform"
        )
    t = np.minimum(up, -lo)
    if np.any(t <= 0):
        raise ValueError(
            f"tolerance must be > 0 on both sides: {int(np.sum(t <= 0))} required points have a "
            "zero limit, so no control point could move at all"
        )
