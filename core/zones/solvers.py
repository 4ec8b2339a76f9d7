"""The convex programs behind :func:`core.zones.radii.solve_radii`.

All solve ``maximize objective(x)  s.t.  G x <= 1, x <= cap`` over a
constraint operator ``G`` (:class:`core.zones.radii.Constraints`: rows formed on
demand) with constraint generation:

* :func:`uniform` — one radius, closed form;
* :func:`max_volume` — ``max sum log x`` by a primal-dual interior point
  method (:func:`ipm_log`), its rows and columns generated as a :class:`Strategy` says;
* :func:`max_min` — ``max min x`` then ``max sum x`` (HiGHS linear programs);
* :func:`correlated` — statistical zones with spatially correlated moves,
  ``||W_s o r||_C <= t_s``, by Kelley cutting planes over the interior point method.

Each takes ``report(detail: str)`` for progress and returns ``(x, info)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linprog

from .interior_point import ipm_log

#: Relative violation below which a constraint counts as satisfied during
#: constraint generation; the final radii are scaled to satisfy every
#: constraint exactly.
VIOLATION = 1e-9

@dataclass(frozen=True)
class Strategy:
    """How the log-volume solver generates its constraints and columns (it reaches the same optimum
    whatever the strategy; the defaults are the fastest measured). Passed in, never set on the module.

    Attributes
    ----------
    prune_below : float
        Working-set rows with a utilization below this are dropped between rounds.
    near_active : float
        Rows outside the working set at or above this utilization (but not violated) join it with
        the violated ones: they are the next to bind, and each round they would otherwise cost is a
        whole interior point solve.
    spread : int
        The first working set: an even subsample of this many rows per column (with the largest row
        sums and each column's most influenced row). Small, because every row of it is in every
        Newton step of the first round; the rounds after it add what binds.
    warm_start : bool
        Restart the interior point after a round from the last solution shrunk by ``warm_shrink``
        (strictly feasible for the rows added) with the last multipliers, centred at ``warm_mu``.
    warm_shrink, warm_mu : float
    early_gap, early_violation : float
        Duality gap per variable below which a round may stop as soon as its iterate violates rows
        outside the working set by more than ``early_violation`` (0: rounds are never ended early).
    hold_columns : bool
        Columns within ``at_cap`` of their cap after a round are held there in the next ones (a held
        column comes down when ``(1/cap - G^T lam) cap < -release``).
    at_cap, release : float
    held_room : float
        Holding columns is given up for a round when it leaves a working row less room than this.
    hold_first : float
        Columns held from the first round: those whose cap times their largest entry is below this.
    """

    prune_below: float = 0.99
    near_active: float = 0.99
    spread: int = 2
    warm_start: bool = True
    warm_shrink: float = 1e-3
    warm_mu: float = 1e-5
    early_gap: float = 1e-4
    early_violation: float = 1e-3
    hold_columns: bool = True
    at_cap: float = 1e-4
    release: float = 1e-9
    held_room: float = 0.05
    hold_first: float = 0.01


#: The fastest measured strategy (the default of :func:`core.zones.radii.solve_radii`).
DEFAULT = Strategy()

#: A plain constraint generation (8 rows per column first, pruning below 0.9, cold restarts, no
#: near-active rows, no early end of a round, no held columns): ``bench_zones`` and the tests solve
#: with it to check that the default strategy reaches the same optimum, faster.
PLAIN = Strategy(spread=8, prune_below=0.9, near_active=np.inf, warm_start=False, early_gap=0.0,
                 hold_columns=False)


def uniform(G, cap, report=None, strategy=DEFAULT):
    """One radius: x = 1 / max row sum (limited by the caps)."""
    rowsum = G.matvec(np.ones(G.shape[1]))
    s = int(np.argmax(rowsum))
    x = np.minimum(np.full(G.shape[1], 1.0 / rowsum[s]), cap)
    info = {"iterations": 0, "rounds": 1, "n_constraints": 1, "kkt": 0.0, "status": "optimal",
            "lam_rows": np.array([s]), "lam": np.array([1.0])}
    return x, info


def max_volume(G, cap, tol=1e-10, max_rounds=60, report=None, strategy=DEFAULT):
    """maximize sum log x  s.t.  G x <= 1, x <= cap  (constraint generation + IPM).

    Rows are generated (the working set grows by the violated and near-active rows, loses the slack
    ones), and so are the columns: after a round, the columns at their cap are held there and leave
    the Newton systems (at g = 1000 a third to two thirds of them), until their multiplier
    ``1 / cap_j - (G^T lam)_j`` says one should come down. The answer satisfies the full problem's
    KKT conditions: every row within 1e-9, every held column with a non-negative multiplier.
    ``strategy`` (:class:`Strategy`) says how the rows and columns are generated.
    """
    n = G.shape[1]
    rows = _initial_rows(G, spread=strategy.spread)
    x0, held, Gn = _first_start(G, cap, rows, strategy)
    lam0 = None
    total_it = 0
    status = f"stopped after {max_rounds} constraint rounds (feasible after scaling)"
    for rnd in range(1, max_rounds + 1):
        solved = rows
        step = None if report is None else (lambda k, r=rnd, m=len(solved), free=int((~held).sum()): report(
            f"round {r}: {m} constraints, {free} free columns, Newton step {k}"))
        Gs = G.rows(solved) if Gn is None else Gn
        x, lam, it, kkt = _round_with_held_columns(
            Gs, cap, x0, held, tol, step, lam0, leaves=lambda x: G.matvec(x).max() > 1 + strategy.early_violation,
            strategy=strategy)
        total_it += it
        u = G.matvec(x)
        over = np.setdiff1d(np.flatnonzero(u > 1 + VIOLATION), solved)
        # A held column whose cap no longer pushes (negative multiplier) must come down.
        release = held & ((1.0 / cap - Gs.T @ lam) * cap < -strategy.release)
        if len(over) == 0 and not release.any():
            status = "optimal"
            break
        if len(over):
            rows = _next_rows(G, u, over, solved, n, strategy)
        x0, held, Gn, lam0 = _next_start(G, cap, x, lam, solved, rows, held, release, strategy)
    x = x / max(1.0, float(u.max()))
    return x, {"iterations": total_it, "rounds": rnd, "n_constraints": len(solved), "kkt": kkt,
               "status": status, "lam_rows": solved, "lam": lam}


def _first_start(G, cap, rows, strategy):
    """The first round's strictly feasible start ``x0``, its held columns and their working rows
    (None when nothing is held from the start)."""
    n = G.shape[1]
    rowsum = G.matvec(np.ones(n))
    x0 = np.minimum(np.full(n, 0.5 / rowsum.max()), 0.5 * cap)
    held = np.zeros(n, dtype=bool)
    Gn = None
    if strategy.hold_columns and strategy.hold_first > 0:
        # Columns that at their cap take little of any row's room most likely end there: held from
        # the first round on (their multipliers decide, as for any held column).
        held = np.asarray(G.column_max) * cap < strategy.hold_first
        Gn = G.rows(rows)
        room = 1.0 - Gn[:, held] @ cap[held]
        if held.any() and room.min() > strategy.held_room:
            free = ~held
            x0[held] = cap[held]
            x0[free] = np.minimum(0.5 * room.min() / max(float((Gn[:, free] @ np.ones(free.sum())).max()), 1e-300),
                                  0.5 * cap[free])
        else:
            held[:] = False
    return x0, held, Gn


def _next_rows(G, u, over, solved, n, strategy):
    """The next working set: drop rows far from active (they cost Newton time and cannot bind soon);
    add the violated ones and the unviolated ones about to bind."""
    near = np.setdiff1d(np.flatnonzero(u >= strategy.near_active), solved)
    near = near[np.argsort(-u[near], kind="stable")[: 2 * n]]
    return np.union1d(solved[u[solved] > strategy.prune_below], np.union1d(_most_violated(G, u, over, n), near))


def _next_start(G, cap, x, lam, solved, rows, held, release, strategy):
    """The next round's start: ``(x0, held, working rows, lam0)``, strictly feasible for ``rows``
    with the columns at their caps held (all freed when they would leave a row no room)."""
    x0 = x.copy()
    x0[release] *= 1 - strategy.warm_shrink
    held = (held & ~release) | (strategy.hold_columns & ~held & (x >= cap * (1 - strategy.at_cap)))
    Gn = G.rows(rows)
    room = 1.0 - Gn[:, held] @ cap[held]
    if held.any() and room.min() <= strategy.held_room:
        held[:] = False          # the held columns would leave a new row no room: free them all
        room = np.ones(len(rows))
    x0[held] = cap[held]
    # Strictly feasible for the next working set: the free columns scaled into the room left.
    free = ~held
    scale = (1 - strategy.warm_shrink) * min(1.0, float(np.min(room / np.maximum(Gn[:, free] @ x0[free], 1e-300))))
    if strategy.warm_start:
        lam_all = np.zeros(G.shape[0])
        lam_all[solved] = lam
        lam0 = lam_all[rows]
        x0[free] *= scale
    else:
        lam0 = None
        x0[free] *= min(scale, 0.9)
    return x0, held, Gn, lam0


def _round_with_held_columns(Gs, cap, x0, held, tol, report, lam0, leaves, strategy=DEFAULT):
    """One interior point solve over the working rows ``Gs`` with the ``held`` columns at their caps.

    The free columns see ``Gs[:, free] x_f <= 1 - Gs[:, held] cap_held``, each row divided by its
    room so the solver's form ``G x <= 1`` holds (multipliers scale with the row). Returns the full
    x, the row multipliers in the original scaling, the Newton steps and the KKT residual.
    """
    if not held.any():
        x, lam, nu, it, kkt = ipm_log(Gs, cap, x0, tol, report=report, lam0=lam0, leaves=leaves,
                                     warm_mu=strategy.warm_mu, early_gap=strategy.early_gap)
        return x, lam, it, kkt
    free = ~held
    room = 1.0 - Gs[:, held] @ cap[held]
    x = x0.copy()

    def full(xf):
        x[free] = xf
        return x

    xf, lam_r, nu, it, kkt = ipm_log(Gs[:, free] / room[:, None], cap[free], x0[free], tol, report=report,
                                     lam0=None if lam0 is None else lam0 * room,
                                     leaves=lambda xf: leaves(full(xf)), warm_mu=strategy.warm_mu,
                                     early_gap=strategy.early_gap)
    return full(xf).copy(), lam_r / room, it, kkt


def max_min(G, cap, max_rounds=60, report=None, strategy=DEFAULT):
    """maximize min x, then sum x, s.t. G x <= 1, x <= cap (HiGHS, constraint generation)."""
    m, n = G.shape
    ub = [(None if not np.isfinite(c) else float(c)) for c in cap]
    rows = _initial_rows(G)
    total_it = 0
    status = f"stopped after {max_rounds} constraint rounds (feasible after scaling)"

    def generate(solve, tol):
        nonlocal rows, total_it
        for rnd in range(1, max_rounds + 1):
            if report is not None:
                report(f"round {rnd}: {len(rows)} constraints (linear program)")
            res = solve(G.rows(rows))
            if res.status != 0:
                raise RuntimeError(f"max_min LP failed: {res.message}")  # pragma: no cover
            total_it += int(res.nit)
            u = G.matvec(np.maximum(res.x[:n], 0.0))
            over = np.setdiff1d(np.flatnonzero(u > 1 + tol), rows)  # HiGHS is feasible to ~1e-7
            if len(over) == 0:
                return res, rnd, True
            rows = np.union1d(rows, _most_violated(G, u, over, n))
        return res, rnd, False

    def stage1(Gs):  # max z s.t. Gs x <= 1, z <= x_J
        A = np.block([[Gs, np.zeros((len(Gs), 1))], [-np.eye(n), np.ones((n, 1))]])
        b = np.r_[np.ones(len(Gs)), np.zeros(n)]
        return linprog(np.r_[np.zeros(n), -1.0], A_ub=A, b_ub=b,
                       bounds=[(0, u) for u in ub] + [(0, None)], method="highs")

    r1, rounds1, ok1 = generate(stage1, VIOLATION)
    zmin = float(r1.x[-1]) * (1 - 1e-9)

    def stage2(Gs):  # max sum x s.t. Gs x <= 1, x >= zmin
        return linprog(-np.ones(n), A_ub=Gs, b_ub=np.ones(len(Gs)),
                       bounds=[(min(zmin, u if u is not None else zmin), u) for u in ub], method="highs")

    # The second stage is nearly degenerate (many rows almost active at x = zmin);
    # a looser tolerance ends it, and the final scaling restores exact feasibility.
    r2, rounds2, ok2 = generate(stage2, 1e-7)
    if ok1 and ok2:
        status = "optimal"
    x = np.maximum(r2.x, 0.0)
    u = G.matvec(x)
    x = x / max(1.0, float(u.max()))
    lam = np.maximum(-np.asarray(r2.ineqlin.marginals), 0.0)
    return x, {"iterations": total_it, "rounds": rounds1 + rounds2, "n_constraints": len(rows),
               "kkt": 0.0, "status": status, "lam_rows": rows, "lam": lam}


def correlated_quadratic(W, r, C, block=8192):
    """``sum_c (W_sc o r)^T C (W_sc o r)`` for every row s of W, in blocks.

    ``W`` is (m, n) — the nominal reference, one component along the normal — or
    (m, n, k) with the k components of ``a_sJ`` (a linear deviation reference)."""
    out = np.empty(W.shape[0])
    for lo in range(0, W.shape[0], block):
        Wb = dense(W[lo:lo + block]) if np.ndim(W) == 2 else np.asarray(W[lo:lo + block])
        Wr = Wb * (r if Wb.ndim == 2 else r[:, None])
        if Wr.ndim == 2:
            out[lo:lo + block] = np.einsum("vj,vj->v", Wr @ C, Wr)
        else:
            out[lo:lo + block] = np.einsum("vjc,vjc->v", np.einsum("jk,vkc->vjc", C, Wr), Wr)
    return np.maximum(out, 0.0)


def correlated(W, t, C, cap, r_start, objective, max_rounds=200, tol=1e-7, report=None):
    """maximize sum log r  s.t.  ||W_s o r||_C <= t_s, r <= cap  (Kelley cutting planes + IPM).

    ``g_s(r) = ||W_s o r||_C / t_s`` is a norm of r, so at any r_bar the cut
    ``a_s . r <= 1`` with ``a_s = W_s o (C (W_s o r_bar)) / (||W_s o r_bar||_C t_s)``
    holds for every feasible r (Cauchy-Schwarz) and is tight at r_bar.
    """
    if W.ndim == 2:
        W = W[:, :, None]                      # one component: the deviation along the normal
    m, n = W.shape[:2]

    def util(r):
        return np.sqrt(correlated_quadratic(W, r, C)) / t

    def cuts(r, idx):
        Wr = W[idx] * r[:, None]
        CWr = np.einsum("jk,vkc->vjc", C, Wr)
        norm = np.sqrt(np.maximum(np.einsum("vjc,vjc->v", CWr, Wr), 1e-300))
        return np.einsum("vjc,vjc->vj", W[idx], CWr) / (norm * t[idx])[:, None]

    r = np.where(r_start > 0, r_start, 1.0)
    u = util(r)
    r = r / u.max()                                  # feasible start: the independent radii, scaled
    if objective == "uniform":
        r1 = np.ones(n)
        r = r1 / util(r1).max()
        r = np.minimum(r, cap)
        return r, {"iterations": 0, "rounds": 1, "n_constraints": 1, "kkt": 0.0, "status": "optimal",
                   "lam_rows": np.zeros(0, dtype=np.int64), "lam": np.zeros(0)}
    u = util(r)
    first = np.unique(np.r_[np.argsort(-u)[: 8 * n], np.argmax(np.linalg.norm(W, axis=2), axis=0)])
    A = cuts(r, first)
    total_it = 0
    status = f"stopped after {max_rounds} cutting-plane rounds (feasible after scaling)"
    for rnd in range(1, max_rounds + 1):
        x0 = np.minimum(0.5 * r / max(1.0, util(r).max()), 0.5 * cap)
        step = None if report is None else (lambda k, r_=rnd, m=len(A): report(
            f"cutting-plane round {r_}: {m} cuts, Newton step {k}"))
        r_new, lam, nu, it, kkt = ipm_log(A, cap, x0, 1e-10, report=step)
        total_it += it
        u = util(r_new)
        worst = float(u.max())
        r = r_new
        if worst <= 1 + tol:
            status = "optimal"
            break
        over = np.flatnonzero(u > 1 + tol)
        add = over[np.argsort(-u[over])[: 4 * n]]
        A = np.vstack([A, cuts(r, add)])
    r = r / max(1.0, float(util(r).max()))
    return r, {"iterations": total_it, "rounds": rnd, "n_constraints": len(A), "kkt": kkt, "status": status,
               "lam_rows": np.zeros(0, dtype=np.int64), "lam": np.zeros(0)}




def _most_violated(G, u, over, n):
    """Rows to add in one constraint-generation round.

    The most violated rows overall, and for each column the violated row it
    pushes hardest, so that new rows spread over the part instead of
    clustering where the violation peaks.
    """
    top = over[np.argsort(-u[over])[: 2 * n]]
    chunk = over[np.argsort(-u[over])[: 50 * n]]  # bounded work per round
    Go = G.rows(chunk) * (u[chunk] - 1.0)[:, None]
    per_col = chunk[np.argmax(Go, axis=0)][Go.max(axis=0) > 0]
    return np.union1d(top, per_col)



def _initial_rows(G, by_sum=64, spread=8):
    """Rows likely to bind: each column's most influenced row, the largest row
    sums, and an even subsample of about ``spread * n`` rows."""
    m, n = G.shape
    rowsum = G.matvec(np.ones(n))
    picks = [np.argsort(-rowsum)[:by_sum], G.column_argmax,
             np.unique(np.linspace(0, m - 1, min(m, spread * n)).round().astype(np.int64))]
    return np.unique(np.concatenate(picks))



def dense(M):
    """``M`` as a dense array (a sparse matrix converted)."""
    return M.toarray() if sp.issparse(M) else np.asarray(M)



def matvec(M, x):
    """``M @ x`` as a flat array, for dense and sparse ``M``."""
    return np.asarray(M @ x).ravel()
