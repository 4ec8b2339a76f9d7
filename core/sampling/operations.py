"""Operation-driven variation (paper section VIII): named displacement patterns
of the control net — bend, twist, stretch, punch — scaled to the largest
amplitude that fits inside the zones, and the labelling of random variants by
how much of their shape each pattern explains.

Patterns are built on the control points' local coordinates ``xi`` in [0, 1]^3
(u, v, w of the envelope frame) and moved along the frame axes:

* ``bend``    along ``direction`` by ``(2 xi_axis - 1)^2``: a bend about the
  other in-plane axis (ends up, middle down);
* ``twist``   along ``direction`` by ``(2 xi_axis - 1)(2 xi_other - 1)``;
* ``stretch`` along ``axis`` by ``(2 xi_axis - 1)``: lengthening;
* ``punch``   along ``direction`` by a Gaussian bump of the distance to ``point``
  (mm), of width ``width`` (mm).

Each pattern is normalized to a largest control displacement of 1 mm.
"""

from __future__ import annotations

import numpy as np

from ..runtime import budget

__all__ = ["PATTERNS", "pattern", "max_amplitude", "limit_amplitude", "operation_variants", "label_variants",
           "outside_zones"]

PATTERNS = ("bend", "twist", "stretch", "punch")
_AXES = {"u": 0, "v": 1, "w": 2}


def _axis(name, default):
    if name is None:
        return default
    if name not in _AXES:
        raise ValueError(f"axis must be u, v or w, got {name!r}")
    return _AXES[name]


def pattern(envelope, kind, axis=None, direction=None, point=None, width=None, frozen=None) -> np.ndarray:
    """Unit displacement pattern of the control net, shape (g, 3), mm.

    Parameters
    ----------
    kind : {"bend", "twist", "stretch", "punch"}
    axis, direction : {"u", "v", "w"}, optional
        Default: ``axis`` the longest frame axis, ``direction`` the shortest
        (the sheet's normal for a flat-ish part).
    point : array_like (3,), optional
        Punch centre, mm (default: the frame centre).
    width : float, optional
        Punch width, mm (default: a quarter of the largest side).
    frozen : bool array (g,), optional
        Frozen control points do not move.
    """
    if kind not in PATTERNS:
        raise ValueError(f"unknown operation {kind!r}; valid: {', '.join(PATTERNS)}")
    order = np.argsort(-envelope.size)
    a = _axis(axis, int(order[0]))
    d = _axis(direction, int(order[-1]))
    xi = envelope.parameters()
    s = 2.0 * xi - 1.0
    dirs = envelope.axes
    if kind == "bend":
        amp = s[:, a] ** 2
        vec = dirs[d]
    elif kind == "twist":
        other = next(i for i in range(3) if i not in (a, d))
        amp = s[:, a] * s[:, other]
        vec = dirs[d]
    elif kind == "stretch":
        amp = s[:, a]
        vec = dirs[a]
    else:
        P = envelope.control_points()
        centre = envelope.origin + envelope.axes.T @ (0.5 * envelope.size) if point is None else np.asarray(point, float)
        w = 0.25 * envelope.size.max() if width is None else float(width)
        if not w > 0:
            raise ValueError("punch width must be > 0 mm")
        amp = np.exp(-0.5 * np.sum((P - centre) ** 2, axis=1) / w**2)
        vec = dirs[d]
    U = amp[:, None] * vec[None, :]
    if frozen is not None:
        U = np.where(np.asarray(frozen, bool)[:, None], 0.0, U)
    peak = np.linalg.norm(U, axis=1).max()
    if not peak > 0:
        raise ValueError(f"the {kind} pattern does not move any free control point")
    return U / peak


def max_amplitude(U, radii) -> float:
    """Largest a with ``|a U_J| <= r_J`` for every control point (inside every ball)."""
    n = np.linalg.norm(U, axis=1)
    moving = n > 1e-12
    if not np.any(moving):
        return 0.0
    return float(np.min(np.asarray(radii)[moving] / n[moving]))


def limit_amplitude(d_unit, lower, upper, required) -> float:
    """Largest a such that the variants ``+a U`` and ``-a U`` stay within the limits:
    rho reaches exactly 1 at one of them.

    Parameters
    ----------
    d_unit : ndarray (V,)
        Deviation of the unit pattern ``U`` with the study's reference, mm.
    lower, upper : ndarray (V,)
        Limits (``lower <= 0 <= upper``), mm; ``required`` (V,) bool.
    """
    d = np.asarray(d_unit, dtype=float)[required]
    up, lo = np.asarray(upper)[required], -np.asarray(lower)[required]
    plus = np.max(np.where(d > 0, d / up, -d / lo))           # rho of +1 mm of the pattern
    minus = np.max(np.where(d < 0, -d / up, d / lo))          # rho of -1 mm
    worst = max(plus, minus)
    # U is normalized to a 1 mm largest control move: a real deformation gives rho of order 1 / limit.
    if not worst > 1e-9:
        raise ValueError("with this reference the pattern is a rigid motion of the part (it does not change "
                         "its deviations): it has no amplitude at which the part reaches its tolerance")
    return 1.0 / worst


def operation_variants(U, radii, count=9, amplitude=None) -> tuple[np.ndarray, np.ndarray]:
    """``count`` variants of one pattern, amplitudes evenly from -a to +a.

    ``a`` is ``amplitude`` if given (e.g. :func:`limit_amplitude`), else the
    largest amplitude inside every zone (:func:`max_amplitude`).

    Returns (displacements (count, g, 3), amplitudes (count,) in mm).
    """
    a = max_amplitude(U, radii) if amplitude is None else float(amplitude)
    amps = np.linspace(-a, a, int(count))
    return amps[:, None, None] * U[None], amps


def outside_zones(U, radii, amplitude, envelope) -> list:
    """Control points that ``amplitude * U`` moves beyond their zone: J, ijk, move, radius, ratio."""
    moves = abs(amplitude) * np.linalg.norm(U, axis=1)
    r = np.asarray(radii, dtype=float)
    out = []
    for J in np.flatnonzero(moves > r * (1 + 1e-9) + 1e-12):
        out.append({"J": int(J), "ijk": [int(a) for a in envelope.ijk(J)], "move_mm": float(moves[J]),
                    "radius_mm": float(r[J]), "ratio": float(moves[J] / r[J]) if r[J] > 0 else None})
    return sorted(out, key=lambda v: -(v["ratio"] or np.inf))


def label_variants(W, normals, patterns: dict, displacements, chunk_bytes: int | None = None) -> dict:
    """How much of each variant's normal deviation the patterns explain.

    Least squares of each variant's deviation field on the patterns' fields
    (the *shape*, not the control displacements), from the normal equations
    summed over blocks of vertices: nothing of size V x K is held (at a million
    vertices the whole fields would take 300 MB).

    Parameters
    ----------
    W : ndarray or sparse (V, g)
    normals : ndarray (V, 3)
    patterns : dict of name -> ndarray (g, 3), mm
    displacements : ndarray (K, g, 3), mm
    chunk_bytes : int, optional
        Size of one block's fields (default ``budget.CHUNK_BYTES``).

    Returns
    -------
    dict with ``names`` (P,), ``coefficients`` (K, P) in pattern units (mm),
    ``shares`` (K, P) of the deviation variance attributed to each pattern
    (they sum to ``explained``), and ``explained`` (K,) = R^2.
    """
    N = np.asarray(normals, dtype=float)
    names = list(patterns)
    fields = np.stack([patterns[n] for n in names] + list(np.asarray(displacements, dtype=float)))  # (P+K, g, 3)
    P, K = len(names), len(fields) - len(names)
    V, g = W.shape
    dP = fields.transpose(1, 0, 2).reshape(g, -1)                      # (g, (P+K) * 3)
    step = max(1, int(chunk_bytes or budget.CHUNK_BYTES) // (8 * 4 * len(fields)))
    gram = np.zeros((P + K, P + K))
    for lo in range(0, V, step):
        sl = slice(lo, min(V, lo + step))
        F = np.einsum("vfc,vc->vf", np.asarray(W[sl] @ dP).reshape(sl.stop - lo, -1, 3), N[sl])  # (n, P+K)
        gram += F.T @ F
    BtB, BtD, total = gram[:P, :P], gram[:P, P:], np.diag(gram)[P:]
    # The minimum-norm solution of the normal equations is that of the least squares (pinv(B) D).
    coef, *_ = np.linalg.lstsq(BtB, BtD, rcond=None)                   # (P, K)
    residual = np.maximum(total - 2 * np.sum(coef * BtD, axis=0) + np.sum(coef * (BtB @ coef), axis=0), 0.0)
    explained = np.where(total > 0, 1.0 - residual / np.maximum(total, 1e-300), 0.0)
    energy = (coef**2) * np.diag(BtB)[:, None]                          # (P, K)
    shares = energy / np.maximum(energy.sum(axis=0, keepdims=True), 1e-300) * np.clip(explained, 0, 1)
    return {"names": names, "coefficients": coef.T, "shares": shares.T, "explained": explained}
