"""Validation (paper section VIII): fit control-point moves to a measured part.

Given a measured deformed part — the same vertices moved (``correspondence =
"vertices"``), or a scan of any sampling and coverage (``"scan"``: each scan point
matched to its closest point on the part's triangles, point to plane, iterated;
see :mod:`core.validation.scan_fit`) — find dP minimizing the distance between the deformed
nominal part and the measurement subject to ``|dP_J| <= r_J`` (convex: a
least-squares objective over balls), solved by an accelerated projected gradient
method (FISTA) on the small normal equations. A scan can be registered (a rigid
motion solved first alone, then jointly with the control moves) and its outliers
are trimmed. Control points far from the part are weakly determined by it, so
a small Tikhonov term regularizes the fit, and fits are judged by the fitted
*shape*, not by single control displacements.

Captured: the real case is reproduced by a variant inside the zones when the
constrained fit's residual RMS is not materially worse than the unconstrained
fit's: ``rms_constrained <= max(capture_ratio * rms_free, rms_free + noise_mm)``
(defaults 1.2 and 0.01 mm). A scan is judged only when it covers enough of the
part (``min_coverage``) and when it is this part: at least ``min_matched`` of its
points lie on the surface the unconstrained fit reaches, and that fit leaves less
than half the tolerance. Otherwise the verdict says which of these failed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..zones.tolerance import unit_normals
from . import scan_fit as sf
from .bounded_least_squares import gram, solve_pair, stack3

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
    verdict : str
        ``"captured"``, ``"not captured"``, ``"insufficient coverage"`` or ``"not this part"``.
    reason : str
    coverage : float
        Share of the part's area within reach of scan points (1 for corresponding vertices).
    matched_points : int
        Scan points on the part's surface (after the trim); V for corresponding vertices.
    registration : dict or None
        The rigid motion applied to the scan: ``rotation_deg`` (3,) rotation vector, ``angle_deg``,
        ``translation_mm`` (3,), about ``centre_mm`` (3,).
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
    verdict: str = ""
    reason: str = ""
    coverage: float = 1.0
    matched_points: int = 0
    registration: dict | None = None

    def to_json(self) -> dict:
        return {"mode": self.mode, "verdict": self.verdict, "reason": self.reason, "coverage": self.coverage,
                "matched_points": self.matched_points, "registration": self.registration,
                "residual_rms_mm": self.residual_rms_mm,
                "residual_max_mm": self.residual_max_mm, "free_residual_rms_mm": self.free_rms_mm,
                "free_residual_max_mm": self.free_max_mm, "captured": self.captured,
                "violations": self.violations, "nearest_variant": self.nearest_variant,
                "nearest_variant_rms_mm": self.nearest_variant_rms_mm, "iterations": self.iterations,
                "notes": self.notes}


def fit_measured(envelope, points, normals, measured, radii, weights=None, variants=None,
                 noise_mm=0.01, capture_ratio=1.2, regularization=1e-3, max_icp=40, faces=None,
                 correspondence="scan", register=False, limit_mm=None, min_coverage=0.3,
                 min_matched=0.9) -> FitResult:
    """Fit dP inside the zones to a measured part.

    Parameters
    ----------
    envelope : Envelope
    points : ndarray, shape (V, 3)
        Nominal part, mm.
    normals : ndarray, shape (V, 3)
        Its unit normals.
    measured : ndarray, shape (V, 3) or (S, 3)
        The measured part: the same vertices moved (``correspondence="vertices"``), or a scan.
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
    faces : ndarray (F, k), required for scans
        The part's polygons (-1 padded).
    correspondence : {"scan", "vertices"}
    register : bool
        Scans: solve a rigid motion of the scan too (alone first, then with the control moves).
    limit_mm : float, optional
        The tolerance scale: an unconstrained fit leaving more than half of it is "not this part".
    min_coverage, min_matched : float
        Shares of the part's area a scan must cover and of the scan's points that must lie on the
        part for a verdict.

    Raises
    ------
    ValueError
        Empty or non-finite measurement; a measurement far from the part or of another size
        (mismatched units or alignment); vertices of another count; a scan without faces.
    """
    X = np.asarray(points, dtype=float)
    M = np.asarray(measured, dtype=float)
    if M.ndim != 2 or M.shape[1] != 3 or len(M) == 0:
        raise ValueError(f"the measured part is empty or not (N, 3) points (shape {M.shape})")
    if not np.all(np.isfinite(M)):
        raise ValueError("the measured part has NaN or infinite coordinates")
    if correspondence not in ("scan", "vertices"):
        raise ValueError(f"correspondence must be 'scan' or 'vertices', got {correspondence!r}")
    radii = np.asarray(radii, dtype=float)
    _check_alignment(X, M)
    W = envelope.weights(X) if weights is None else weights
    N = unit_normals(normals, len(X))
    if correspondence == "vertices":
        if len(M) != len(X):
            raise ValueError(f"corresponding vertices need the part's {len(X)} vertices; the measured part has "
                             f"{len(M)} points (fit it as a scan)")
        A = stack3(W)                                        # (3V, 3g): x' - x = A vec(dP)
        free, cons, it = solve_pair(A, (M - X).ravel(), radii, regularization)
        res_c = np.linalg.norm(X + np.asarray(W @ cons) - M, axis=1)
        res_f = np.linalg.norm(X + np.asarray(W @ free) - M, axis=1)
        rms_c, rms_f = _rms(res_c), _rms(res_f)
        fit = FitResult(cons, free, res_c, rms_c, float(np.max(np.abs(res_c))), rms_f, float(np.max(np.abs(res_f))),
                        False, [], mode="vertices", iterations=it, matched_points=len(X))
    else:
        if faces is None:
            raise ValueError("fitting a scan needs the part's faces (its surface)")
        fit = _fit_scan(envelope, X, N, M, radii, W, faces, noise_mm, regularization, max_icp, register)
    _judge(fit, envelope, radii, noise_mm, capture_ratio, limit_mm, min_coverage, min_matched, len(M))
    if variants is not None and len(variants):
        diffs = np.asarray(variants, dtype=float) - fit.displacements[None]
        if fit.mode == "vertices":                  # whole shapes
            G = gram(W)
            ms = np.einsum("kjc,jl,klc->k", diffs, G, diffs) / len(X)
        else:                                       # a scan sees the shape along the normal only
            Wd = W.toarray() if sp.issparse(W) else np.asarray(W)
            ms = np.array([np.mean(np.einsum("vc,vc->v", Wd @ d, N) ** 2) for d in diffs])
        fit.nearest_variant = int(np.argmin(ms))
        fit.nearest_variant_rms_mm = float(np.sqrt(max(ms[fit.nearest_variant], 0.0)))
    return fit


def same_faces(faces_a, faces_b) -> bool:
    """The measured mesh is the part's own mesh (the same faces): its vertices correspond."""
    if faces_a is None or faces_b is None:
        return False
    a, b = np.asarray(faces_a), np.asarray(faces_b)
    return a.shape == b.shape and bool(np.array_equal(a, b))


def tolerance_scale(lower, upper, required) -> float | None:
    """The largest limit (mm) over the required vertices: the ``limit_mm`` of :func:`fit_measured`."""
    req = np.asarray(required, dtype=bool)
    if not req.any():
        return None
    return float(np.max(np.maximum(-np.asarray(lower)[req], np.asarray(upper)[req])))


def _rms(r) -> float:
    return float(np.sqrt(np.mean(np.square(r)))) if len(r) else 0.0


class _Rigid:
    """A rigid motion of the scan about its centre: m -> R (m - c) + c + t."""

    def __init__(self, centre):
        self.c, self.R, self.t = np.asarray(centre, dtype=float), np.eye(3), np.zeros(3)

    def apply(self, M):
        return (M - self.c) @ self.R.T + self.c + self.t

    def compose(self, w, t):
        """Follow the current motion by a rotation w about the moved centre c + t, then a translation t."""
        self.R = sf.rotation(w) @ self.R
        self.t = self.t + t

    def describe(self) -> dict:
        w = _rotation_vector(self.R)
        return {"rotation_deg": np.degrees(w).tolist(), "angle_deg": float(np.degrees(np.linalg.norm(w))),
                "translation_mm": self.t.tolist(), "centre_mm": self.c.tolist()}


def _rotation_vector(R) -> np.ndarray:
    angle = float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0)))
    if angle < 1e-12:
        return np.zeros(3)
    v = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return v * angle


def _icp(surface, X, W, M, rigid, radii, regularization, noise_mm, floor_mm, max_icp, constrained, solve_rigid,
         dP=None, rigid_only=False):
    """Iterate closest points and the least-squares fit. Returns (dP, inlier mask, iterations, rounds)."""
    g = W.shape[1]
    dP = np.zeros((g, 3)) if dP is None else dP
    iters = rounds = 0
    inl = np.ones(len(M), dtype=bool)
    last_rms = np.inf
    for rounds in range(1, max_icp + 1):
        S = rigid.apply(M)
        Y = X + np.asarray(W @ dP)
        tri, bary, Q, n = surface.match(Y, S)
        inl = sf.trim_mask(np.linalg.norm(S - Q, axis=1), noise_mm, floor_mm)
        rows, _ = sf.surface_rows(W, surface.tris, tri[inl], bary[inl], n[inl])
        y0 = np.einsum("sc,scd->sd", bary[inl], X[surface.tris[tri[inl]]])
        target = np.einsum("sd,sd->s", S[inl] - y0, n[inl])
        rms = _rms(target - rows @ dP.ravel())
        if rigid_only:
            cols = sf.rigid_columns(S[inl], rigid.c + rigid.t, n[inl])
            step = np.linalg.lstsq(cols, -(target - rows @ dP.ravel()), rcond=None)[0]
            w, t, new = step[:3], step[3:], dP
        else:
            A = rows
            if solve_rigid:
                A = np.hstack([rows, -sf.rigid_columns(S[inl], rigid.c + rigid.t, n[inl])])
            warm = np.vstack([dP, np.zeros((2, 3))]) if solve_rigid else dP
            free, cons, k = solve_pair(A, target, radii, regularization, free_tail=6 if solve_rigid else 0,
                                        warm=warm, constrained=constrained)
            iters += k
            sol = cons if constrained else free
            new = sol[:g]
            w, t = (sol[g:g + 2].ravel()[:3], sol[g:g + 2].ravel()[3:]) if solve_rigid else (np.zeros(3), np.zeros(3))
        rigid.compose(w, t)
        change = float(np.max(np.abs(new - dP))) if len(new) else 0.0
        dP = new
        moved = float(np.linalg.norm(t)) + float(np.linalg.norm(w)) * float(np.ptp(X, axis=0).max())
        # Converged: nothing moves any more, or the fit no longer improves while moves are tiny (a
        # rigid motion drifting between the registration and the zones changes nothing seen).
        if (change < 1e-5 and moved < 1e-5) or (last_rms - rms < 1e-4 * rms + 1e-9 and max(change, moved) < 1e-3):
            break
        last_rms = rms
    return dP, inl, iters, rounds


def _fit_scan(env, X, N, M, radii, W, faces, noise_mm, regularization, max_icp, register) -> FitResult:
    surface = sf.Surface(faces, len(X))
    T = surface.tris
    edge = float(np.median(np.linalg.norm(X[T[:, 0]] - X[T[:, 1]], axis=1))) if len(T) else 1.0
    spacing = sf.scan_spacing(M)
    floor_mm = 3.0 * max(spacing, edge)            # the trim never cuts closer than the sampling allows
    notes = []
    centre = M.mean(axis=0)
    rigid_f = _Rigid(centre)
    if register:                                   # the best-fit rigid start
        _icp(surface, X, W, M, rigid_f, radii, regularization, noise_mm, floor_mm, max_icp, False, True,
             rigid_only=True)
    rigid_c = _Rigid(centre)
    rigid_c.R, rigid_c.t = rigid_f.R.copy(), rigid_f.t.copy()
    free, inl_f, it_f, rounds_f = _icp(surface, X, W, M, rigid_f, radii, regularization, noise_mm, floor_mm,
                                       max_icp, False, register)
    cons, inl_c, it_c, rounds_c = _icp(surface, X, W, M, rigid_c, radii, regularization, noise_mm, floor_mm,
                                       max_icp, True, register)
    if max(rounds_f, rounds_c) >= max_icp:
        notes.append(f"closest-point matching still changing after {max_icp} rounds")
    res_f, on_f = _scan_residual(surface, X, W, free, rigid_f.apply(M), noise_mm, spacing)
    res_c, _ = _scan_residual(surface, X, W, cons, rigid_c.apply(M), noise_mm, spacing, on_f)
    share_f = float(np.mean(on_f))
    Sc = rigid_c.apply(M)
    Yc = X + np.asarray(W @ cons)
    # A scan point speaks for the surface within two of its spacings (or mesh edges), but no further
    # than a twenty-fifth of the part's size: a sparse scan's points stand for less than its gaps.
    size = float(np.linalg.norm(np.ptp(X, axis=0)))
    cov = sf.coverage(Yc, faces, Sc, reach_mm=2.0 * max(edge, min(spacing, 0.02 * size)))
    # Per vertex (for the heat map): signed distance along the normal to the nearest scan point, 0 uncovered.
    _, nn = cKDTree(Sc).query(Yc)
    per_vertex = np.where(cov.covered, np.einsum("vc,vc->v", Sc[nn] - Yc, N), 0.0)
    fit = FitResult(cons, free, per_vertex, _rms(res_c), float(np.max(np.abs(res_c))) if len(res_c) else 0.0,
                    _rms(res_f), float(np.max(np.abs(res_f))) if len(res_f) else 0.0, False, [], mode="scan",
                    iterations=it_f + it_c, notes=notes, coverage=cov.share, matched_points=int(on_f.sum()),
                    registration=rigid_c.describe() if register else None)
    fit._matched_share = share_f
    return fit


def _scan_residual(surface, X, W, dP, S, noise_mm, spacing_mm, keep=None):
    """Signed point-to-plane residuals of the scan points on the fitted surface (those on it, or
    ``keep``), and which points lie on it: within three noise levels or robust sigmas, or half the
    scan's spacing (a noisy point at the part's edge lies beside it, not above it)."""
    tri, bary, Q, n = surface.match(X + np.asarray(W @ dP), S)
    dist = np.linalg.norm(S - Q, axis=1)
    on = dist <= max(3.0 * noise_mm, 3.0 * 1.4826 * float(np.median(dist)), 0.5 * spacing_mm) + 1e-12
    mask = on if keep is None else keep
    return np.einsum("sd,sd->s", S - Q, n)[mask], on


def _judge(fit, envelope, radii, noise_mm, capture_ratio, limit_mm, min_coverage, min_matched, n_points) -> None:
    """Violations, the capture test and the verdict with its reason."""
    norms = np.linalg.norm(fit.free_displacements, axis=1)
    for J in np.flatnonzero(norms > radii * (1 + 1e-6) + 1e-9):
        fit.violations.append({"J": int(J), "ijk": [int(a) for a in envelope.ijk(J)],
                               "displacement_mm": float(norms[J]), "radius_mm": float(radii[J]),
                               "ratio": float(norms[J] / radii[J]) if radii[J] > 0 else None})
    fit.violations.sort(key=lambda v: -(v["ratio"] or np.inf))
    rms_c, rms_f = fit.residual_rms_mm, fit.free_rms_mm
    close = rms_c <= max(capture_ratio * rms_f, rms_f + noise_mm)
    matched = getattr(fit, "_matched_share", 1.0)
    moving = int(np.sum(np.asarray(radii) > 0))
    if fit.mode == "scan" and fit.matched_points < moving:
        fit.verdict = "insufficient coverage"
        fit.reason = (f"the scan has {fit.matched_points} points on the part, fewer than the {moving} control "
                      "points whose moves it should tell: too sparse to judge whether the zones capture it")
    elif fit.mode == "scan" and fit.coverage < min_coverage:
        fit.verdict = "insufficient coverage"
        fit.reason = (f"the scan covers {100 * fit.coverage:.0f} % of the part's area; at least "
                      f"{100 * min_coverage:.0f} % is needed to judge whether the zones capture it")
    elif fit.mode == "scan" and matched < min_matched:
        fit.verdict = "not this part"
        fit.reason = (f"only {100 * matched:.0f} % of the {n_points} scan points lie on the part's surface even "
                      "after the unconstrained fit: the scan is another part, or not aligned (try --register)")
    elif limit_mm is not None and rms_f > 0.5 * float(limit_mm):
        fit.verdict = "not this part"
        fit.reason = (f"even the unconstrained fit leaves {rms_f:.3f} mm RMS against a tolerance of "
                      f"{float(limit_mm):g} mm: the measured part is another shape, or not aligned")
    elif close:
        fit.verdict = "captured"
        fit.reason = (f"inside the zones the fit leaves {rms_c:.4f} mm RMS, as close as the unconstrained fit "
                      f"({rms_f:.4f} mm)")
    else:
        worst = fit.violations[0] if fit.violations else None
        fit.verdict = "not captured"
        fit.reason = (f"inside the zones the fit leaves {rms_c:.4f} mm RMS against {rms_f:.4f} mm unconstrained"
                      + (f"; the shape needs P{''.join(map(str, worst['ijk']))} moved {worst['displacement_mm']:.3f} "
                         f"mm, beyond its {worst['radius_mm']:.3f} mm zone" if worst else ""))
    if fit.mode == "scan" and fit.verdict in ("captured", "not captured") and fit.coverage < 0.9:
        fit.reason += f" (judged on the {100 * fit.coverage:.0f} % of the part the scan covers)"
    fit.captured = fit.verdict == "captured"


def _check_alignment(X, M):
    size_x = np.ptp(X, axis=0).max()
    size_m = np.ptp(M, axis=0).max() if len(M) > 1 else 0.0
    if size_m > 0:
        ratio = size_m / size_x
        if ratio > 3 or ratio < 0.05:
            raise ValueError(f"the measured part is {ratio:.3g} times the size of the part "
                             f"({size_m:.4g} vs {size_x:.4g}): mismatched units?")
    lo, hi = X.min(axis=0) - 0.1 * size_x, X.max(axis=0) + 0.1 * size_x
    inside = float(np.mean(np.all((M >= lo) & (M <= hi), axis=1)))
    if inside < 0.5:
        gap = np.linalg.norm(M.mean(axis=0) - X.mean(axis=0))
        raise ValueError(f"the measured part lies {gap:.4g} mm away from the part (centre to centre, the "
                         f"part is {size_x:.4g} mm; {100 * inside:.0f} % of its points are near the part): "
                         "align it to the part's coordinate system first")
