"""A primal-dual interior point method for ``min -sum log x  s.t.  G x <= 1, x <= cap`` (Mehrotra's
predictor-corrector): the engine of the log-volume zones (:func:`core.zones.solvers.max_volume`)
and of the correlated zones' cutting planes. G is dense (m, n); the Newton matrix is factorised by
numpy's LAPACK at each step.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

#: Rows whose Newton weight ``lam / s`` is below this fraction of the largest are left out of the
#: Newton matrix (they add nothing at double precision). Much larger values make the directions
#: inexact enough to stall the method.
LIVE_WEIGHT = 1e-12


def ipm_log(G, cap, x0, tol, max_iter=300, report=None, lam0=None, leaves=None, warm_mu=1e-5,
            early_gap=1e-4):
    """Primal-dual interior point for: min -sum log x  s.t.  G x <= 1, x <= cap.

    Starts from a strictly feasible x0 and stays primal feasible; ``lam0`` (per row of G), the
    multipliers of a neighbouring problem, starts it warm (near the end of the central path, at
    complementarity ``warm_mu``). ``leaves(x) -> bool``, asked once the duality gap is below
    ``early_gap`` per variable (and again at each further hundredfold drop), ends the solve
    early when the iterate already leaves a wider problem (constraint generation: this round's
    optimum would not be the answer anyway).

    Returns x, lam (per row of G), nu (per capped column), iterations, KKT residual.
    """
    m, n = G.shape
    capped = np.flatnonzero(np.isfinite(cap))
    c = cap[capped]
    x = x0.astype(float).copy()
    s = 1.0 - G @ x
    z = c - x[capped]
    if lam0 is None:
        lam = (n / max(m, 1)) * s.mean() / s
        nu = np.full(len(capped), 1e-3) / np.maximum(z, 1e-300) * (z.mean() if len(z) else 1.0)
    else:
        lam = np.maximum(lam0, warm_mu / s)
        nu = warm_mu / np.maximum(z, 1e-300)
    check_gap = early_gap * n
    # The weighted rows and the Newton matrix are rebuilt each step into buffers made once.
    buffers = (np.empty((m, n)), np.empty((n, n)))
    for it in range(1, max_iter + 1):
        if report is not None:
            report(it)
        grad = -1.0 / x + G.T @ lam
        grad[capped] += nu
        gap = lam @ s + nu @ z
        stat = np.max(np.abs(x * grad))
        if gap < tol * n and stat < 1e-8:
            break
        if leaves is not None and gap < check_gap:
            if leaves(x):
                break
            check_gap = gap / 100      # each check reads the whole problem: a few per solve
        state = _ipm_step(G, capped, c, (x, s, z, lam, nu), grad, gap / (m + len(capped)), buffers)
        if state is None:
            break                 # round-off floor reached: keep the last interior iterate
        x, s, z, lam, nu = state
    grad = -1.0 / x + G.T @ lam
    grad[capped] += nu
    kkt = float(max(np.max(np.abs(x * grad)), np.max(lam * s, initial=0.0),
                    np.max(nu * z, initial=0.0)))
    return x, lam, nu, it, kkt


def _newton_matrix(G, x, s, lam, capped, nu, z, buffers):
    """The Newton matrix ``G^T diag(lam / s) G + diag(1 / x^2) + diag(nu / z)`` (capped columns),
    into ``buffers`` (made once a solve), and its Cholesky factor (None where it is not definite)."""
    Gd_buf, H_buf = buffers
    m, n = G.shape
    # Rows whose weight lam / s has fallen below LIVE_WEIGHT of the largest add nothing to H at
    # double precision; left in, they cost the product and, once tiny, subnormal arithmetic.
    w = lam / s
    live = w > LIVE_WEIGHT * w.max() if len(w) else np.zeros(0, dtype=bool)
    k = int(live.sum())
    if 2 * k > m:             # scaling every row (dead ones by 0) streams; gathering does not
        Gd = np.multiply(G, np.sqrt(np.where(live, w, 0.0))[:, None], out=Gd_buf)
    else:
        keep = np.flatnonzero(live)
        Gd = np.take(G, keep, axis=0, out=Gd_buf[:k], mode="clip")   # "raise" would buffer
        Gd *= np.sqrt(w[keep])[:, None]
    H = np.matmul(Gd.T, Gd, out=H_buf)            # symmetric rank-k update
    H[np.diag_indices(n)] += 1.0 / x**2
    H[capped, capped] += nu / z
    try:
        # numpy's LAPACK, like the product before it: scipy's own BLAS threads would compete
        # with numpy's, still spinning after the product (3-4x slower on 2 cores).
        # Its lower factor is C-ordered: the transpose, upper and Fortran-ordered, needs no copy.
        cho = (np.linalg.cholesky(H).T, False)
    except np.linalg.LinAlgError:
        cho = None
    return H, cho


def _ipm_step(G, capped, c, state, grad, mu, buffers):
    """One Mehrotra predictor-corrector step from ``state = (x, s, z, lam, nu)`` at complementarity
    ``mu``; the next state, or None where the step would leave the interior (round-off floor)."""
    x, s, z, lam, nu = state
    n_dual = len(lam) + len(capped)
    H, cho = _newton_matrix(G, x, s, lam, capped, nu, z, buffers)

    def direction(sigma_mu):
        rhs = -grad - G.T @ ((sigma_mu - lam * s) / s)
        rhs[capped] -= (sigma_mu - nu * z) / z
        dx = sla.cho_solve(cho, rhs, check_finite=False) if cho is not None else np.linalg.lstsq(H, rhs, rcond=None)[0]
        ds = -(G @ dx)
        dz = -dx[capped]
        dlam = (sigma_mu - lam * s - lam * ds) / s
        dnu = (sigma_mu - nu * z - nu * dz) / z
        return dx, ds, dz, dlam, dnu

    # Predictor (affine) step to choose the centring parameter (Mehrotra).
    dx, ds, dz, dlam, dnu = direction(0.0)
    ap = _max_step((x, dx), (s, ds), (z, dz))
    ad = _max_step((lam, dlam), (nu, dnu))
    mu_aff = ((lam + ad * dlam) @ (s + ap * ds) + (nu + ad * dnu) @ (z + ap * dz)) / n_dual
    sigma = min(1.0, max(1e-4, (mu_aff / mu) ** 3))
    dx, ds, dz, dlam, dnu = direction(sigma * mu)
    ap = min(1.0, 0.995 * _max_step((x, dx), (s, ds), (z, dz)))
    ad = min(1.0, 0.995 * _max_step((lam, dlam), (nu, dnu)))
    x_new = x + ap * dx
    s_new = 1.0 - G @ x_new   # recomputed, not updated, to avoid drift
    if s_new.min() <= 0 or x_new.min() <= 0:
        return None
    return x_new, s_new, c - x_new[capped], lam + ad * dlam, nu + ad * dnu


def _max_step(*pairs) -> float:
    """Largest a with v + a dv >= 0 for every (v, dv) pair (inf if unbounded)."""
    a = np.inf
    for v, dv in pairs:
        neg = dv < 0
        if np.any(neg):
            a = min(a, float(np.min(-v[neg] / dv[neg])))
    return a
