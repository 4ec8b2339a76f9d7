"""Least squares of control moves with each move held in its ball: the solver behind
:func:`core.validation.fitting.fit_measured` (an accelerated projected gradient with adaptive
restarts, beside the unconstrained, regularized solution).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def stack3(W):
    """(3V, 3g) matrix mapping vec(dP) (J-major) to vec(x' - x) (vertex-major)."""
    if sp.issparse(W):
        return sp.kron(sp.csr_array(W), sp.identity(3), format="csr")
    return np.kron(np.asarray(W), np.eye(3))


def gram(W):
    """W^T W (g, g), dense."""
    Wd = W.toarray() if sp.issparse(W) else np.asarray(W)
    return Wd.T @ Wd


def solve_pair(A, target, radii, regularization, iterations=3000, tol=1e-12, free_tail=0, warm=None,
                constrained=True):
    """Unconstrained (regularized) and ball-constrained least squares of ``A vec(dP) ~ target``.

    ``free_tail`` trailing unknowns (a rigid motion) are never constrained nor (almost) regularized:
    a rigid motion the control moves could also make (an envelope reproduces rigid motions) goes to
    them, not to the zones. They are eliminated exactly (Schur complement), so the constrained solve
    runs on the control moves alone. ``warm`` starts the constrained solve; ``constrained=False``
    skips it (None). Solutions are (n / 3, 3) arrays, the tail in the last rows.
    Returns (free, constrained, iterations)."""
    H = A.T @ A
    H = H.toarray() if sp.issparse(H) else np.asarray(H)
    b = np.asarray(A.T @ target).ravel()
    n = H.shape[0]
    m = n - free_tail
    lam = regularization * max(np.trace(H[:m, :m]) / m, 1e-300)
    Hd, bd = H[:m, :m] + lam * np.eye(m), b[:m]
    if free_tail:
        Hrr = H[m:, m:] + 1e-9 * max(np.trace(H[m:, m:]) / free_tail, 1e-300) * np.eye(free_tail)
        Hdr, br = H[:m, m:], b[m:]
        K = np.linalg.solve(Hrr, np.column_stack([Hdr.T, br]))        # Hrr^-1 [Hrd, br]
        Hd, bd = Hd - Hdr @ K[:, :-1], bd - Hdr @ K[:, -1]

        def tail(d):
            return K[:, -1] - K[:, :-1] @ d
    else:
        def tail(d):
            return np.zeros(0)
    d_free = np.linalg.solve(Hd, bd)
    free = np.concatenate([d_free, tail(d_free)]).reshape(-1, 3)
    if not constrained:
        return free, None, 0
    # FISTA with projection onto the balls, restarted whenever the momentum points uphill.
    L = float(np.linalg.eigvalsh(Hd)[-1])
    start = d_free if warm is None else np.asarray(warm, dtype=float).ravel()[:m]
    x = project_to_balls(start.reshape(-1, 3), radii)
    y, t = x.copy(), 1.0
    scale = max(1.0, float(np.max(radii, initial=1.0)))
    k = 0
    for k in range(1, iterations + 1):
        grad = (Hd @ y.ravel() - bd).reshape(-1, 3)
        x_new = project_to_balls(y - grad / L, radii)
        if np.sum((y - x_new) * (x_new - x)) > 0:           # adaptive restart
            t = 1.0
        t_new = 0.5 * (1 + np.sqrt(1 + 4 * t * t))
        y = x_new + ((t - 1) / t_new) * (x_new - x)
        step = np.max(np.abs(x_new - x))
        x, t = x_new, t_new
        if step < tol * scale:
            break
    cons = np.concatenate([x.ravel(), tail(x.ravel())]).reshape(-1, 3)
    return free, cons, k


def project_to_balls(P, radii):
    """Each row of P (g, 3) moved into its ball of radius radii[J] (the nearest point)."""
    norm = np.linalg.norm(P, axis=1)
    outside = norm > radii
    scale = np.ones_like(norm)
    scale[outside] = radii[outside] / norm[outside]
    return P * scale[:, None]
