"""Influence zones: from a form tolerance to a radius per control point (eq. 7).

Each control point J may move anywhere in a ball of radius ``r_J`` (mm). The
paper's "maximize r_j" (one objective per point) is made one convex problem
(see docs/design.md, section 3):

``worst_case``
    Every displacement inside the balls conforms. As W >= 0, the largest
    ``|d_s|`` over the balls is ``sum_J W_sJ r_J``, so the constraints are
    ``W r <= t`` (linear).
``statistical``
    ``dP_J ~ N(0, (r_J / eta)^2 I_3)`` independently gives
    ``d_s ~ N(0, sum_J W_sJ^2 r_J^2 / eta^2)``; asking
    ``P(|d_s| <= t_s) >= 2 Phi(eta) - 1`` at every point gives
    ``(W o W)(r o r) <= t o t``, linear in ``r^2``. The radii are the
    ``eta``-sigma extent of the sampling Gaussian, so they do not depend on
    ``eta``; ``eta`` fixes the per-point rate (see :func:`eta_table`).

Objectives: ``max_volume`` (maximize ``sum log r``, the largest product of
balls: convex, unique, non-uniform radii) solved by a primal-dual interior
point method with constraint generation (10^5 constraints are cheap: only the
few that can bind enter the Newton systems); ``uniform`` (one radius, closed
form); ``max_min`` (maximize the smallest radius, then the sum; linear
programs solved with HiGHS).
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from . import solvers
from .constraints import Constraints, binding_by_utilization, binding_points, columns_of, powered, sample_rows
from .solvers import dense, matvec
from .tolerance import Tolerance, unit_normals

__all__ = ["solve_radii", "RadiiResult", "eta_table", "resolve_frozen", "PSEWarning",
           "MODES", "OBJECTIVES"]

MODES = ("worst_case", "statistical")
OBJECTIVES = ("max_volume", "uniform", "max_min")

#: Radius (as a multiple of the largest limit) given to a control point with no
#: influence on any sample point when no ``max_radius`` is set.
UNINFLUENCED_CAP_FACTOR = 10.0

_AXES = {"u": 0, "v": 1, "w": 2, "i": 0, "j": 1, "k": 2}


class PSEWarning(UserWarning):
    """Something the engineer should know about, but not an error."""


@dataclass
class RadiiResult:
    """Influence radii and how they were found.

    Attributes
    ----------
    radii : ndarray, shape (g,)
        Ball radius per control point, mm (0 for frozen points).
    mode, objective : str
    eta : float
        Reliability coefficient (sampling sigma = r / eta).
    frozen, capped, uninfluenced : ndarray of bool, shape (g,)
        Frozen points; points held at ``max_radius``; points with no influence
        on any sample point (capped, with a warning).
    binding : list of ndarray of int
        Per control point, the sample points whose constraint is active and
        that the point influences, most binding first (at most 5).
    objective_value : float
        ``sum log r`` over the non-frozen points (mm).
    status : str
        ``"optimal"`` or a description of what went wrong.
    slack : ndarray, shape (V,)
        Per point, the limit minus the worst-case (or eta-sigma) deviation,
        mm; NaN where the point is not required.
    utilization : ndarray, shape (V,)
        Worst-case (or eta-sigma) deviation over the limit; <= 1 conforms.
    kkt_residual : float
        Largest relative violation of the optimality conditions.
    iterations, rounds, n_constraints : int
        Interior-point iterations, constraint-generation rounds, and the
        number of constraints that entered the final problem.
    messages : list of str
    seconds : float
    """

    radii: np.ndarray
    mode: str
    objective: str
    eta: float
    frozen: np.ndarray
    capped: np.ndarray
    uninfluenced: np.ndarray
    binding: list
    objective_value: float
    status: str
    slack: np.ndarray
    utilization: np.ndarray
    kkt_residual: float
    iterations: int = 0
    rounds: int = 0
    n_constraints: int = 0
    messages: list = field(default_factory=list)
    seconds: float = 0.0

    @property
    def per_point_rate(self) -> float:
        """Guaranteed per-point conformance rate: 1 (worst case) or 2 Phi(eta) - 1."""
        return 1.0 if self.mode == "worst_case" else float(2 * stats.norm.cdf(self.eta) - 1)

    def stats(self) -> dict:
        """Min, mean, max of the radii over the non-frozen points, mm."""
        r = self.radii[~self.frozen]
        return {"min": float(r.min()), "mean": float(r.mean()), "max": float(r.max())}


def eta_table(etas=(1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5, 5.0, 6.0)) -> dict:
    """Reliability coefficient eta against the per-point conformance rate.

    Returns
    -------
    dict of lists
        ``eta``; ``per_point_rate`` = 2 Phi(eta) - 1; ``per_point_ppm_out``
        = parts per million outside the limit at one point.
    """
    eta = np.atleast_1d(np.asarray(etas, dtype=float))
    if np.any(~np.isfinite(eta)) or np.any(eta <= 0):
        raise ValueError("eta values must be finite and > 0")
    out = 2 * stats.norm.sf(eta)
    return {"eta": eta.tolist(), "per_point_rate": (1 - out).tolist(),
            "per_point_ppm_out": (1e6 * out).tolist()}


def resolve_frozen(frozen, counts) -> np.ndarray:
    """Frozen control points as a boolean mask, shape (g,).

    Parameters
    ----------
    frozen : None, bool mask (g,) or counts-shaped, or a list of entries
        Entries are ``(i, j, k)`` triples or row specifications ``"u=0"``,
        ``"w=-1"`` (``i/j/k`` are accepted for ``u/v/w``) that freeze a whole
        layer of the net — the paper's "freezing rows" for local variation.
    counts : tuple of 3 int
    """
    counts = tuple(int(c) for c in counts)
    g = int(np.prod(counts))
    mask = np.zeros(counts, dtype=bool)
    if frozen is None:
        return mask.ravel()
    if isinstance(frozen, np.ndarray) and frozen.dtype == bool:
        if frozen.shape == counts:
            return frozen.ravel().copy()
        if frozen.shape == (g,):
            return frozen.copy()
        raise ValueError(f"frozen mask must have shape ({g},) or {counts}, got {frozen.shape}")
    for entry in frozen:
        if isinstance(entry, str):
            key, _, val = entry.replace(" ", "").partition("=")
            if key not in _AXES or not val.lstrip("-").isdigit():
                raise ValueError(f"frozen row {entry!r} not understood; write e.g. 'u=0' or 'w=-1'")
            axis, idx = _AXES[key], int(val)
            if not -counts[axis] <= idx < counts[axis]:
                raise ValueError(f"frozen row {entry!r}: index out of range for {counts[axis]} points along {key}")
            sl = [slice(None)] * 3
            sl[axis] = idx
            mask[tuple(sl)] = True
        elif isinstance(entry, dict):
            if set(entry) != {"axis", "index"}:
                raise ValueError(f"frozen row {entry!r} needs exactly 'axis' and 'index'")
            mask |= resolve_frozen([f"{entry['axis']}={entry['index']}"], counts).reshape(counts)
        else:
            try:
                ijk = tuple(entry)
            except TypeError:
                ijk = ()
            if len(ijk) != 3 or not all(isinstance(x, (int, np.integer)) and not isinstance(x, bool)
                                        for x in ijk):
                raise ValueError(f"frozen entry {entry!r} must be a point [i, j, k] of three integers "
                                 "or a row such as 'u=0' or 'w=-1'")
            if not all(0 <= x < c for x, c in zip(ijk, counts)):
                raise ValueError(f"frozen point {tuple(ijk)} out of range for counts {counts}")
            mask[ijk] = True
    return mask.ravel()


def solve_radii(envelope, points, normals, tolerance, mode="worst_case", eta=3.0,
                objective="max_volume", frozen=None, max_radius=None, sample_points=None,
                weights=None, correlation=None, progress=None, reference=None,
                strategy=solvers.DEFAULT) -> RadiiResult:
    """Largest influence zones that keep the part within tolerance.

    Parameters
    ----------
    envelope : Envelope
    points : array_like, shape (V, 3)
        Part points (usually all vertices), mm.
    normals : array_like, shape (V, 3)
        Outward normals (normalized here; zero length is an error).
    tolerance : Tolerance, float or array_like (V,)
        Deviation limits; a number or (V,) array means ``|d| <= t``.
    mode : {"worst_case", "statistical"}
    eta : float
        Reliability coefficient, > 0 (statistical sampling sigma = r / eta).
    objective : {"max_volume", "uniform", "max_min"}
    frozen : see :func:`resolve_frozen`
    max_radius : float, optional
        Cap on every radius, mm. Control points with little influence get
        very large radii without it.
    sample_points : None, int or array_like of int
        Points where the constraints are imposed: all required points
        (default), about that many evenly spread points, or these indices.
        The result reports the utilization at every point.
    weights : ndarray or sparse, shape (V, g), optional
        ``envelope.weights(points)`` if already computed.
    correlation : ndarray, shape (g, g), optional
        Correlation between control points of the statistical sampling (see
        :func:`core.sampling.sampler.correlation_matrix`). In ``statistical`` mode the
        per-point condition becomes ``(W_s o r)^T C (W_s o r) <= t_s^2``
        (convex; solved by cutting planes over the independent solution).
        Worst-case zones hold for any distribution inside the balls and
        ignore it.
    reference : core.reference.datums.Reference, optional
        How deviations are measured (default: nominal, along the normal in the
        CAD frame). With a best-fit or locator reference the constraints use
        ``B_sJ = |a_sJ|`` in place of ``W_sJ`` (exact for both modes).
    progress : callable(detail: str), optional
        Called at every constraint round and Newton step of the solver
        (e.g. ``"round 2: 310 constraints, Newton step 14"``).
    strategy : core.zones.solvers.Strategy, optional
        How the log-volume solver generates its rows and columns (the same optimum whatever it is;
        the default is the fastest measured).

    Returns
    -------
    RadiiResult

    Raises
    ------
    ValueError
        Unknown mode or objective, eta <= 0, bad tolerance (t <= 0, lower > 0),
        zero-length normals, shape mismatches, all control points frozen.
    """
    t0 = time.perf_counter()
    p = _checked_problem(envelope, points, normals, tolerance, mode, eta, objective, frozen, max_radius,
                         sample_points, weights, correlation, reference)
    G, x, uninfluenced, messages = _constraints(envelope, p)
    active = ~(G.column_max <= 0)
    info = {"iterations": 0, "rounds": 0, "n_constraints": 0, "kkt": 0.0, "status": "optimal",
            "lam_rows": np.zeros(0, dtype=np.int64), "lam": np.zeros(0)}
    if np.any(active):
        G = G.restrict(active)
        cap = np.full(G.shape[1], np.inf if p.max_radius is None else p.max_radius ** p.power)
        solver = {"uniform": solvers.uniform, "max_min": solvers.max_min, "max_volume": solvers.max_volume}[objective]
        x[active], info = solver(G, cap, report=progress, strategy=strategy)
    C = _correlation(correlation, p, objective) if correlation is not None and mode == "statistical" else None
    if C is not None:
        x[active], info = _solve_correlated(p, C, x, active, objective, progress)
    radii, capped = _radii_of(p, x, uninfluenced)
    util, slack = _utilization(p, radii, C, messages)
    if C is not None:
        binding = binding_by_utilization(p.W, radii, util, p.frozen)
    elif np.any(active):
        binding = binding_points(G, x[active], p.rows, info, p.free[active], p.g)
    else:
        binding = [np.zeros(0, dtype=np.int64) for _ in range(p.g)]
    obj = float(np.sum(np.log(radii[p.free]))) if np.all(radii[p.free] > 0) else -np.inf
    return RadiiResult(radii, mode, objective, p.eta, p.frozen, capped, uninfluenced, binding, obj,
                       info["status"], slack, util, info["kkt"], info["iterations"], info["rounds"],
                       info["n_constraints"], messages, time.perf_counter() - t0)


@dataclass
class _Problem:
    """The checked inputs of :func:`solve_radii`, and what its stages share."""

    points: np.ndarray          # (V, 3) mm
    normals: np.ndarray         # (V, 3) unit
    limits: object              # core.zones.tolerance.Limits
    eta: float
    frozen: np.ndarray          # (g,) bool
    max_radius: float | None
    W: object                   # (V, g) weights, or B = |a_sJ| for a linear reference
    A3: np.ndarray | None       # (V, g, 3) a_sJ, for correlated statistical zones with a reference
    rows: np.ndarray            # the sample rows
    power: int                  # 1: x = r (worst case); 2: x = r^2 (statistical)
    Wp: object = None           # W ** power over every row (set by _constraints)

    @property
    def g(self) -> int:
        return self.W.shape[1]

    @property
    def free(self) -> np.ndarray:
        return np.flatnonzero(~self.frozen)

    @property
    def all_rows(self) -> bool:
        return len(self.rows) == len(self.points)


def _checked_problem(envelope, points, normals, tolerance, mode, eta, objective, frozen, max_radius,
                     sample_points, weights, correlation, reference) -> _Problem:
    """The inputs checked and resolved (ValueError naming the first bad one)."""
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; valid: {', '.join(MODES)}")
    if objective not in OBJECTIVES:
        raise ValueError(f"unknown objective {objective!r}; valid: {', '.join(OBJECTIVES)}")
    eta = float(eta)
    if not np.isfinite(eta) or eta <= 0:
        raise ValueError(f"eta must be a finite number > 0, got {eta}")
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points must be a non-empty (V, 3) array, got shape {pts.shape}")
    V, g = len(pts), envelope.g
    N = unit_normals(normals, V)
    limits = Tolerance.coerce(tolerance).resolve(V)
    frozen_mask = resolve_frozen(frozen, envelope.counts)
    if frozen_mask.all():
        raise ValueError("all control points are frozen: nothing may move, so there is no zone to compute")
    if max_radius is not None:
        max_radius = float(max_radius)
        if not np.isfinite(max_radius) or max_radius <= 0:
            raise ValueError(f"max_radius must be a finite number > 0 mm, got {max_radius}")
    W = envelope.weights(pts) if weights is None else weights
    if W.shape != (V, g):
        raise ValueError(f"weights must have shape ({V}, {g}), got {W.shape}")
    rows = sample_rows(sample_points, limits.required, V)
    A3 = None
    if reference is not None and not reference.is_nominal:
        if correlation is not None and mode == "statistical":
            A3 = reference.rows(W, N, pts)                 # (V, g, 3): the correlated form needs a_sJ
        W = reference.magnitudes(W, N, pts)                # B_sJ = |a_sJ| in place of W_sJ
    return _Problem(pts, N, limits, eta, frozen_mask, max_radius, W, A3, rows, 1 if mode == "worst_case" else 2)


def _constraints(envelope, p: _Problem):
    """Constraints ``G x <= 1`` with x = r (worst case) or r^2 (statistical), over the sample rows
    and the free columns (G is never copied in full); the start ``x`` (the uninfluenced columns at
    their cap), the uninfluenced control points (g,) and the messages so far."""
    t = p.limits.t
    Wp = p.Wp = powered(p.W, p.power)
    free = p.free
    G = Constraints(Wp if p.all_rows else Wp[p.rows], 1.0 / t[p.rows] ** p.power, free)
    no_inf = G.column_max <= 0
    messages = []
    uninfluenced = np.zeros(p.g, dtype=bool)
    cap_value = p.max_radius if p.max_radius is not None else UNINFLUENCED_CAP_FACTOR * float(t[p.limits.required].max())
    if np.any(no_inf):
        uninfluenced[free[no_inf]] = True
        ijk = [tuple(int(a) for a in envelope.ijk(J)) for J in free[no_inf]]
        msg = (f"{int(no_inf.sum())} control points influence no sample point and were capped at "
               f"{cap_value:g} mm: {ijk[:8]}{' ...' if len(ijk) > 8 else ''}")
        messages.append(msg)
        warnings.warn(msg, PSEWarning, stacklevel=3)
    x = np.zeros(len(free))
    x[no_inf] = cap_value ** p.power
    return G, x, uninfluenced, messages


def _correlation(correlation, p: _Problem, objective: str) -> np.ndarray:
    C = np.asarray(correlation, dtype=float)
    if C.shape != (p.g, p.g):
        raise ValueError(f"correlation must have shape ({p.g}, {p.g}), got {C.shape}")
    if objective == "max_min":
        raise ValueError("objective 'max_min' is not available with a spatial correlation; "
                         "use 'max_volume' or 'uniform'")
    return C


def _solve_correlated(p: _Problem, C, x, active, objective, progress):
    """Statistical zones under a spatial correlation, started from the independent solution."""
    cols = p.free[active]
    Wc = dense(columns_of(p.W, cols)) if p.A3 is None else p.A3[:, cols, :]
    Wc = Wc if p.all_rows else Wc[p.rows]
    r_cap = np.full(len(cols), np.inf if p.max_radius is None else p.max_radius)
    r_act, info = solvers.correlated(Wc, p.limits.t[p.rows], C[np.ix_(cols, cols)], r_cap, np.sqrt(x[active]),
                                     objective, report=progress)
    return r_act**2, info


def _radii_of(p: _Problem, x, uninfluenced):
    """The radii (g,) mm from the solution x, and which are at their cap (g,) bool."""
    radii = np.zeros(p.g)
    radii[p.free] = x ** (1.0 / p.power)
    capped = np.zeros(p.g, dtype=bool)
    if p.max_radius is not None:
        capped[p.free] = radii[p.free] >= p.max_radius * (1 - 1e-9)
        radii = np.minimum(radii, p.max_radius)
    return radii, capped | uninfluenced


def _utilization(p: _Problem, radii, C, messages):
    """Utilization and slack at every point (V,), not only the sampled ones (NaN where nothing is
    required); a message where an unsampled point is over its limit."""
    if C is not None:
        dev = np.sqrt(solvers.correlated_quadratic(p.W if p.A3 is None else p.A3, radii, C))
    else:
        dev = matvec(p.Wp, radii ** p.power) ** (1.0 / p.power)
    t, required = p.limits.t, p.limits.required
    with np.errstate(divide="ignore", invalid="ignore"):
        util = np.where(required, dev / t, np.nan)
    slack = np.where(required, t - dev, np.nan)
    worst_unsampled = np.nanmax(util)
    if worst_unsampled > 1 + 1e-9:
        messages.append(f"sampled constraints hold, but the utilization reaches {worst_unsampled:.4f} "
                        "at points that were not sampled; use more sample points")
    return util, slack
