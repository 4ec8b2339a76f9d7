"""Validation (paper section VIII): fit control-point moves to a measured part.

Given a measured deformed part — the same vertices moved, or an unordered scan
(point cloud) matched by closest points — find dP minimizing the distance
between the deformed nominal part and the measurement subject to
``|dP_J| <= r_J`` (convex: a least-squares objective over balls), solved by an
accelerated projected gradient method (FISTA) on the small g x g normal
equations. Control points far from the part are weakly determined by it, so
a small Tikhonov term regularizes the fit, and fits are judged by the fitted
*shape*, not by single control displacements.

Captured: the real case is reproduced by a variant inside the zones when the
constrained fit's residual RMS is not materially worse than the unconstrained
fit's: ``rms_constrained <= max(capture_ratio * rms_free, rms_free + noise_mm)``
(defaults 1.2 and 0.01 mm).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from .tolerance import deformation_matrix, unit_normals

__all__ = ["FitResult", "fit_measured"]


@dataclass
class FitResult:
    """A fit of control displacements to a measured part (lengths in mm).

    Attributes
    ----------
    displacements : ndarray, shape (g, 3)
        Constrained fit (inside the zones).
    free_displacements : ndarray, shape (g, 3)
        Unconstrained (regularized) fit.
    residual : ndarray, shape (V,)
        Per vertex, the remaining distance to the measurement after the
        constrained fit (signed along the normal for scans).
    residual_rms_mm, residual_max_mm : float
    free_rms_mm, free_max_mm : float
        The same for the unconstrained fit.
    captured : bool
    violations : list of dict
        Control points the unconstrained fit moves beyond their zone:
        ``J``, ``ijk``, ``displacement_mm``, ``radius_mm``, ``ratio``.
    nearest_variant : int or None
        Index of the kept variant whose shape is closest to the fitted shape.
    nearest_variant_rms_mm : float or None
    mode : str
        ``"vertices"`` or ``"scan"``.
    iterations : int
    """

    displacements: np.ndarray
    free_displacements: np.ndarray
    residual: np.ndarray
    residual_rms_mm: float
    residual_max_mm: float
    free_rms_mm: float
    free_max_mm: float
    captured: bool
    violations: list
    nearest_variant: int | None = None
    nearest_variant_rms_mm: float | None = None
    mode: str = "vertices"
    iterations: int = 0
    notes: list = field(default_factory=list)

    def to_json(self) -> dict:
        return {"mode": self.mode, "residual_rms_mm": self.residual_rms_mm,
                "residual_max_mm": self.residual_max_mm, "free_residual_rms_mm": self.free_rms_mm,
                "free_residual_max_mm": self.free_max_mm, "captured": self.captured,
                "violations": self.violations, "nearest_variant": self.nearest_variant,
                "nearest_variant_rms_mm": self.nearest_variant_rms_mm, "iterations": self.iterations,
                "notes": self.notes}


def fit_measured(envelope, points, normals, measured, radii, weights=None, variants=None,
                 noise_mm=0.01, capture_ratio=1.2, regularization=1e-3, max_icp=30) -> FitResult:
    """Fit dP inside the zones to a measured part.

    Parameters
    ----------
    envelope : Envelope
    points : ndarray, shape (V, 3)
        Nominal part, mm.
    normals : ndarray, shape (V, 3)
        Its unit normals (used for scans: point-to-plane distances).
    measured : ndarray, shape (V, 3) or (S, 3)
        The measured part: the same vertices moved (same count and order),
        or a scan of any sampling (matched by closest points, iterated).
        A scan with exactly V points is taken as corresponding vertices.
    radii : ndarray, shape (g,)
        Zone radii, mm (0 = frozen).
    weights : ndarray or sparse (V, g), optional
        ``envelope.weights(points)``.
    variants : ndarray, shape (K, g, 3), optional
        Simulated variants, to name the nearest one.
    noise_mm, capture_ratio : float
        Capture threshold (see the module docstring).
    regularization : float
        Tikhonov weight relative to the mean diagonal of the normal matrix.

    Raises
    ------
    ValueError
        Empty or non-finite measurement; a measurement far from the part or
        of another size (mismatched units or alignment).
    """
    X = np.asarray(points, dtype=float)
    M = np.asarray(measured, dtype=float)
    if M.ndim != 2 or M.shape[1] != 3 or len(M) == 0:
        raise ValueError(f"the measured part is empty or not (N, 3) points (shape {M.shape})")
    if not np.all(np.isfinite(M)):
        raise ValueError("the measured part has NaN or infinite coordinates")
    radii = np.asarray(radii, dtype=float)
    _check_alignment(X, M)
    W = envelope.weights(X) if weights is None else weights
    N = unit_normals(normals, len(X))
    g = envelope.g
    notes = []
    if len(M) == len(X):
        mode = "vertices"
        A = _stack3(W)                                        # (3V, 3g): x' - x = A vec(dP)
        target = (M - X).ravel()
        free, cons, it = _solve_pair(A, target, radii, regularization)
        res_c = np.linalg.norm(X + np.asarray(W @ cons) - M, axis=1)
        res_f = np.linalg.norm(X + np.asarray(W @ free) - M, axis=1)
    else:
        mode = "scan"
        tree = cKDTree(M)
        cons = np.zeros((g, 3))
        it = 0
        prev = None
        for icp in range(max_icp):
            deformed = X + np.asarray(W @ cons)
            _, nn = tree.query(deformed)                      # each vertex -> closest scan point
            if prev is not None and np.mean(nn != prev) < 1e-3:
                break
            prev = nn
            A = deformation_matrix(W, N)                      # point-to-plane rows
            target = np.einsum("vc,vc->v", M[nn] - X, N)
            free, cons, k = _solve_pair(A, target, radii, regularization)
            it += k
        else:
            notes.append(f"closest-point matching still changing after {max_icp} rounds")
        res_c = _plane_residual(X + np.asarray(W @ cons), N, M, tree)
        res_f = _plane_residual(X + np.asarray(W @ free), N, M, cKDTree(M))
    rms_c, rms_f = float(np.sqrt(np.mean(res_c**2))), float(np.sqrt(np.mean(res_f**2)))
    captured = rms_c <= max(capture_ratio * rms_f, rms_f + noise_mm)
    violations = []
    norms = np.linalg.norm(free, axis=1)
    for J in np.flatnonzero(norms > radii * (1 + 1e-6) + 1e-9):
        violations.append({"J": int(J), "ijk": [int(a) for a in envelope.ijk(J)],
                           "displacement_mm": float(norms[J]), "radius_mm": float(radii[J]),
                           "ratio": float(norms[J] / radii[J]) if radii[J] > 0 else None})
    violations.sort(key=lambda v: -(v["ratio"] or np.inf))
    nearest = nearest_rms = None
    if variants is not None and len(variants):
        G = _gram(W)
        diffs = np.asarray(variants, dtype=float) - cons[None]
        ms = np.einsum("kjc,jl,klc->k", diffs, G, diffs) / len(X)
        nearest = int(np.argmin(ms))
        nearest_rms = float(np.sqrt(max(ms[nearest], 0.0)))
    return FitResult(cons, free, res_c, rms_c, float(np.max(np.abs(res_c))), rms_f,
                     float(np.max(np.abs(res_f))), bool(captured), violations, nearest, nearest_rms, mode, it,
                     notes)


def _check_alignment(X, M):
    size_x = np.ptp(X, axis=0).max()
    size_m = np.ptp(M, axis=0).max() if len(M) > 1 else 0.0
    if size_m > 0:
        ratio = size_m / size_x
        if ratio > 3 or ratio < 1 / 3:
            raise ValueError(f"the measured part is {ratio:.3g} times the size of the part "
                             f"({size_m:.4g} vs {size_x:.4g}): mismatched units?")
    gap = np.linalg.norm(M.mean(axis=0) - X.mean(axis=0))
    if gap > 0.25 * size_x:
        raise ValueError(f"the measured part lies {gap:.4g} mm away from the part (centre to centre, the "
                         f"part is {size_x:.4g} mm): align it to the part's coordinate system first")


def _stack3(W):
    """(3V, 3g) matrix mapping vec(dP) (J-major) to vec(x' - x) (vertex-major)."""
    if sp.issparse(W):
        return sp.kron(sp.csr_array(W), sp.identity(3), format="csr")
    return np.kron(np.asarray(W), np.eye(3))


def _gram(W):
    Wd = W.toarray() if sp.issparse(W) else np.asarray(W)
    return Wd.T @ Wd


def _solve_pair(A, target, radii, regularization, iterations=3000, tol=1e-12):
    """Unconstrained (regularized) and ball-constrained least squares of ``A vec(dP) ~ target``."""
    H = A.T @ A
    H = H.toarray() if sp.issparse(H) else np.asarray(H)
    b = np.asarray(A.T @ target).ravel()
    n = H.shape[0]
    lam = regularization * max(np.trace(H) / n, 1e-300)
    Hr = H + lam * np.eye(n)
    free = np.linalg.solve(Hr, b).reshape(-1, 3)
    # FISTA with projection onto the balls.
    L = float(np.linalg.eigvalsh(Hr)[-1])
    x = _project(free, radii)
    y, t = x.copy(), 1.0
    k = 0
    for k in range(1, iterations + 1):
        grad = (Hr @ y.ravel() - b).reshape(-1, 3)
        x_new = _project(y - grad / L, radii)
        t_new = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = x_new + ((t - 1) / t_new) * (x_new - x)
        step = np.max(np.abs(x_new - x))
        x, t = x_new, t_new
        if step < tol * max(1.0, np.max(radii)):
            break
    return free, x, k


def _project(P, radii):
    norm = np.linalg.norm(P, axis=1)
    outside = norm > radii
    scale = np.ones_like(norm)
    scale[outside] = radii[outside] / norm[outside]
    return P * scale[:, None]


def _plane_residual(deformed, N, M, tree):
    """Signed distance along the normal from each deformed vertex to its nearest scan point."""
    _, nn = tree.query(deformed)
    return np.einsum("vc,vc->v", M[nn] - deformed, N)
