"""Influence zones (eq. 4-7): feasibility, optimality, statistics, freezing, bad input."""

import numpy as np
import pytest
import scipy.sparse as sp
from scipy import stats
from scipy.optimize import minimize

from core import (
    Envelope,
    PSEWarning,
    Tolerance,
    deformation_matrix,
    deviations,
    eta_table,
    hinge_plate,
    resolve_frozen,
    solve_radii,
    vertex_normals,
)


@pytest.fixture(scope="module")
def plate():
    part = hinge_plate(spacing=2.0)
    normals = vertex_normals(part.vertices, part.faces)
    env = Envelope.around(part.vertices, counts=(2, 3, 4), padding=0.02)
    return part, normals, env


def dense(W):
    return W.toarray() if sp.issparse(W) else np.asarray(W)


def test_worst_case_constraints_hold_and_adversarial_moves_conform(plate):
    part, N, env = plate
    res = solve_radii(env, part.vertices, N, 1.0, mode="worst_case", max_radius=10.0)
    assert res.status == "optimal"
    W = dense(env.weights(part.vertices))
    worst = W @ res.radii
    assert worst.max() <= 1.0 * (1 + 1e-9)
    np.testing.assert_allclose(res.utilization, worst)
    np.testing.assert_allclose(res.slack, 1.0 - worst)
    rng = np.random.default_rng(0)
    # random displacements anywhere inside the balls
    for _ in range(20):
        direction = rng.normal(size=(env.g, 3))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        dP = direction * (res.radii * rng.random(env.g) ** (1 / 3))[:, None]
        d = deviations(W, N, dP)
        assert np.abs(d).max() <= 1.0 + 1e-9
    # adversarial: every control point pushed along +/- the normal of a binding point
    binding = np.unique(np.concatenate([b[:1] for b in res.binding if len(b)]))
    assert len(binding) > 0
    for s in binding:
        for sign in (1.0, -1.0):
            dP = sign * res.radii[:, None] * N[s][None, :]
            d_s = deviations(W[[s]], N[[s]], dP)[0]
            assert abs(d_s) == pytest.approx(1.0, rel=1e-7)  # binding: exactly on the limit
            assert abs(d_s) <= 1.0 + 1e-9


def test_statistical_mc_exceedance_at_binding_points(plate):
    part, N, env = plate
    eta = 2.0  # a larger per-point rate makes the check sharper at equal Q
    res = solve_radii(env, part.vertices, N, 1.0, mode="statistical", eta=eta, max_radius=10.0)
    W = dense(env.weights(part.vertices))
    np.testing.assert_array_less(np.sqrt((W**2) @ res.radii**2), 1.0 + 1e-9)
    points = np.unique(np.concatenate([b[:1] for b in res.binding if len(b)]))[:4]
    Q = 200_000
    rng = np.random.default_rng(1)
    sigma = res.radii / eta
    p_expected = 2 * stats.norm.sf(eta)
    se = np.sqrt(p_expected * (1 - p_expected) / Q)
    for s in points:
        assert res.utilization[s] == pytest.approx(1.0, rel=1e-7)
        # d_s = sum_J W_sJ N_s . dP_J, with N_s . dP_J ~ N(0, sigma_J^2)
        z = rng.normal(size=(Q, env.g)) * sigma
        d = z @ W[s]
        p_hat = np.mean(np.abs(d) > 1.0)
        assert abs(p_hat - p_expected) < 4 * se, (s, p_hat, p_expected)


@pytest.mark.parametrize("mode", ["worst_case", "statistical"])
def test_max_volume_equals_brute_force_optimum_on_small_case(mode):
    rng = np.random.default_rng(2)
    pts = rng.random((150, 3)) * [60.0, 40.0, 20.0]
    N = rng.normal(size=(150, 3))
    env = Envelope.around(pts, counts=(2, 2, 3))
    tol = rng.uniform(0.5, 1.5, 150)
    res = solve_radii(env, pts, N, tol, mode=mode)
    W = dense(env.weights(pts))
    p = 1 if mode == "worst_case" else 2
    G = W**p / tol[:, None] ** p
    # brute force: SLSQP on log radii from many starts
    best = None
    for seed in range(5):
        y0 = np.log(np.random.default_rng(seed).uniform(0.05, 0.3, env.g))
        sol = minimize(lambda y: -y.sum(), y0, jac=lambda y: -np.ones_like(y), method="SLSQP",
                       constraints=[{"type": "ineq", "fun": lambda y: 1 - G @ np.exp(p * y),
                                     "jac": lambda y: -G * (p * np.exp(p * y))[None, :]}],
                       options={"maxiter": 1000, "ftol": 1e-14})
        if best is None or sol.fun < best.fun:
            best = sol
    r_bf = np.exp(best.x)
    assert res.objective_value >= -best.fun - 1e-7
    assert res.objective_value == pytest.approx(-best.fun, abs=1e-5)
    np.testing.assert_allclose(res.radii, r_bf, rtol=2e-3)
    assert res.kkt_residual < 1e-6


@pytest.mark.parametrize("mode", ["worst_case", "statistical"])
@pytest.mark.parametrize("at_cap", [None, 0.5, "previous strategy"])
def test_constraint_generation_reaches_the_optimum_over_every_constraint(mode, at_cap, monkeypatch):
    """Several rounds (pruned working sets, near-active rows, warm restarts, rounds ended early,
    columns held at their caps) end at the optimum of one interior point solve over all 19k
    constraints at once. With ``at_cap = 0.5`` columns are held that must come down again; the
    plain strategy (cold restarts, nothing held) ends there too."""
    from dataclasses import replace

    from core.zones import solvers as zone_solvers
    from core.zones.interior_point import ipm_log
    released = []
    strategy = zone_solvers.DEFAULT
    if at_cap == "previous strategy":
        strategy = zone_solvers.PLAIN
        at_cap = None
    elif at_cap is not None:
        strategy = replace(zone_solvers.DEFAULT, at_cap=at_cap)
        held_round = zone_solvers._round_with_held_columns

        def spy(Gs, cap, x0, held, *args, **kw):
            released.append(held.copy())
            return held_round(Gs, cap, x0, held, *args, **kw)
        monkeypatch.setattr(zone_solvers, "_round_with_held_columns", spy)
    part = hinge_plate(spacing=1.0)
    N = vertex_normals(part.vertices, part.faces)
    env = Envelope.around(part.vertices, counts=(5, 5, 4), padding=0.02)
    res = solve_radii(env, part.vertices, N, 1.0, mode=mode, max_radius=10.0, strategy=strategy)
    assert res.status == "optimal" and res.rounds >= 3
    assert res.n_constraints < len(part.vertices) // 10
    p = 1 if mode == "worst_case" else 2
    G = dense(env.weights(part.vertices)) ** p
    cap = np.full(env.g, 10.0**p)
    x0 = np.minimum(np.full(env.g, 0.5 / G.sum(axis=1).max()), 0.5 * cap)
    x, *_ = ipm_log(G, cap, x0, 1e-12)
    x /= max(1.0, (G @ x).max())
    assert res.objective_value == pytest.approx(np.log(x).sum() / p, abs=1e-7)
    np.testing.assert_allclose(res.radii, x ** (1 / p), rtol=1e-5)
    if at_cap is not None:   # some held column was let go again, and it ends below its cap
        came_down = np.flatnonzero(np.any([a & ~b for a, b in zip(released, released[1:])], axis=0))
        assert len(came_down) and np.all(x[came_down] < cap[came_down] * (1 - 1e-3))


def test_kkt_conditions_hold(plate):
    part, N, env = plate
    res = solve_radii(env, part.vertices, N, 1.0, mode="worst_case")
    assert res.kkt_residual < 1e-6
    # independent check: stationarity 1/r = W^T lambda with lambda >= 0 on active rows (NNLS)
    from scipy.optimize import nnls
    W = dense(env.weights(part.vertices))
    active = np.flatnonzero(res.utilization > 1 - 1e-7)
    lam, resid = nnls(W[active].T * res.radii[:, None], np.ones(env.g))
    assert resid < 1e-5


@pytest.mark.parametrize("mode", ["worst_case", "statistical"])
def test_uniform_equals_closed_form(plate, mode):
    part, N, env = plate
    res = solve_radii(env, part.vertices, N, 0.8, mode=mode, objective="uniform")
    W = dense(env.weights(part.vertices))
    if mode == "worst_case":
        expected = np.min(0.8 / W.sum(axis=1))          # = 0.8 by partition of unity
        assert expected == pytest.approx(0.8)
    else:
        expected = np.min(0.8 / np.sqrt((W**2).sum(axis=1)))
    np.testing.assert_allclose(res.radii, expected, rtol=1e-12)


@pytest.mark.parametrize("mode", ["worst_case", "statistical"])
def test_max_min_maximizes_the_smallest_radius(plate, mode):
    part, N, env = plate
    mm = solve_radii(env, part.vertices, N, 1.0, mode=mode, objective="max_min", max_radius=10.0)
    un = solve_radii(env, part.vertices, N, 1.0, mode=mode, objective="uniform")
    mv = solve_radii(env, part.vertices, N, 1.0, mode=mode, max_radius=10.0)
    assert mm.status == "optimal"
    assert mm.radii.min() >= un.radii.min() * (1 - 1e-6)
    assert mm.radii.min() >= mv.radii.min() * (1 - 1e-6)
    assert np.nanmax(mm.utilization) <= 1 + 1e-9
    assert mv.objective_value >= mm.objective_value - 1e-9


def test_freezing_a_row_zeroes_it_and_enlarges_the_rest(plate):
    part, N, env = plate
    frozen = resolve_frozen(["w=0"], env.counts)
    assert frozen.sum() == 2 * 3
    # uniform: every remaining radius grows (the frozen row no longer uses the budget)
    base_u = solve_radii(env, part.vertices, N, 1.0, objective="uniform")
    fr_u = solve_radii(env, part.vertices, N, 1.0, objective="uniform", frozen=["w=0"])
    np.testing.assert_array_equal(fr_u.radii[frozen], 0.0)
    assert np.all(fr_u.radii[~frozen] > base_u.radii[~frozen] * (1 + 1e-4))
    # max_volume: the remaining balls have a larger product (they may trade radius among themselves)
    base = solve_radii(env, part.vertices, N, 1.0, max_radius=10.0)
    fr = solve_radii(env, part.vertices, N, 1.0, max_radius=10.0, frozen=["w=0"])
    np.testing.assert_array_equal(fr.radii[frozen], 0.0)
    assert fr.objective_value > np.log(base.radii[~frozen]).sum() + 0.1
    assert np.median(fr.radii[~frozen] / base.radii[~frozen]) > 1.0
    assert np.nanmax(fr.utilization) <= 1 + 1e-9


def test_non_uniform_zone_shrinks_only_radii_that_influence_it():
    part = hinge_plate(spacing=2.0)
    N = vertex_normals(part.vertices, part.faces)
    env = Envelope.around(part.vertices, counts=(6, 3, 3), basis="bspline", degree=(2, 2, 2), padding=0.02)
    half = part.vertices[:, 0] < 50.0
    tol = Tolerance.symmetric(1.0).with_region(half, limit=0.5)
    base = solve_radii(env, part.vertices, N, 1.0, max_radius=10.0)
    tight = solve_radii(env, part.vertices, N, tol, max_radius=10.0)
    W = dense(env.weights(part.vertices))
    share = W[half].sum(axis=0) / W.sum(axis=0)       # how much of J's influence lies on the half
    ratio = tight.radii / base.radii
    influences = (share > 0.3) & ~base.capped
    elsewhere = share < 0.02
    assert influences.sum() >= 10 and elsewhere.sum() >= 10
    assert np.all(ratio[influences] < 0.8)
    assert np.all((ratio[elsewhere] > 0.9) & (ratio[elsewhere] < 1.1))
    lim = tol.resolve(len(N))
    assert np.all(W @ tight.radii <= lim.t * (1 + 1e-9))


def test_uninfluenced_control_points_are_capped_with_a_warning():
    rng = np.random.default_rng(3)
    pts = rng.random((400, 3)) * [100.0, 50.0, 10.0]
    N = np.tile([0.0, 0.0, 1.0], (400, 1))
    env = Envelope.around(np.vstack([pts, [[300.0, 50.0, 10.0]]]), counts=(8, 3, 3), basis="bspline", degree=1)
    with pytest.warns(PSEWarning, match="influence no sample point"):
        res = solve_radii(env, pts, N, 1.0, max_radius=4.0)
    assert res.uninfluenced.any()
    np.testing.assert_allclose(res.radii[res.uninfluenced], 4.0)
    assert np.all(res.capped[res.uninfluenced])
    assert res.messages


def test_sample_points_subset_reports_every_point(plate):
    part, N, env = plate
    res = solve_radii(env, part.vertices, N, 1.0, sample_points=300, max_radius=10.0)
    assert res.utilization.shape == (len(part.vertices),)
    full = solve_radii(env, part.vertices, N, 1.0, max_radius=10.0)
    # fewer constraints: radii at least as large (volume at least as large)
    assert res.objective_value >= full.objective_value - 1e-9


def test_excluded_points_carry_no_constraint(plate):
    part, N, env = plate
    flange = part.groups["flange"]
    tol = Tolerance.symmetric(1.0).excluding(flange)
    res = solve_radii(env, part.vertices, N, tol, max_radius=10.0)
    assert np.all(np.isnan(res.utilization[flange]))
    assert np.nanmax(res.utilization) <= 1 + 1e-9


def test_tolerance_conventions():
    lim = Tolerance.profile(2.0).resolve(3)
    np.testing.assert_allclose(lim.lower, -1.0)
    np.testing.assert_allclose(lim.upper, 1.0)
    lim = Tolerance(-0.3, 0.7).resolve(2)
    np.testing.assert_allclose(lim.t, 0.3)
    lim = Tolerance.coerce(np.array([0.5, 1.0, 2.0])).resolve(3)
    np.testing.assert_allclose(lim.t, [0.5, 1.0, 2.0])
    assert Tolerance.coerce(1.0).describe() == "|d| <= 1 mm"


def test_eta_table():
    tab = eta_table([1.0, 2.0, 3.0])
    np.testing.assert_allclose(tab["per_point_rate"], [0.682689492, 0.954499736, 0.997300204], atol=1e-9)
    assert tab["per_point_ppm_out"][2] == pytest.approx(2699.796, rel=1e-5)
    with pytest.raises(ValueError, match="eta"):
        eta_table([0.0])


def test_deformation_matrix_matches_deviations_dense_and_sparse():
    rng = np.random.default_rng(4)
    pts = rng.random((200, 3)) * 50
    N = rng.normal(size=(200, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    dP = rng.normal(size=(5 * 4 * 4, 3))
    for kw in (dict(), dict(basis="bspline", degree=2)):
        env = Envelope.around(pts, counts=(5, 4, 4), **kw)
        W = env.weights(pts)
        A = deformation_matrix(W, N)
        d_manual = np.einsum("vc,vc->v", env.deform(pts, dP) - pts, N)
        np.testing.assert_allclose(A @ dP.ravel(), d_manual, atol=1e-12)
        np.testing.assert_allclose(deviations(W, N, dP), d_manual, atol=1e-12)
        np.testing.assert_allclose(deviations(W, N, np.stack([dP, 2 * dP]))[:, 1], 2 * d_manual, atol=1e-12)
        A32 = deformation_matrix(W, N, rows=[3, 7], dtype=np.float32)
        assert A32.dtype == np.float32 and A32.shape == (2, 3 * env.g)


def test_resolve_frozen_forms():
    counts = (2, 3, 4)
    np.testing.assert_array_equal(np.flatnonzero(resolve_frozen([(1, 2, 3)], counts)), [23])
    m = resolve_frozen(["u=0", "k=-1"], counts).reshape(counts)
    assert m[0].all() and m[:, :, 3].all() and m.sum() == 12 + 6 - 3
    m2 = resolve_frozen([{"axis": "v", "index": 1}], counts).reshape(counts)
    assert m2[:, 1].all() and m2.sum() == 8
    mask = np.zeros(24, bool)
    mask[5] = True
    np.testing.assert_array_equal(resolve_frozen(mask, counts), mask)
    for bad, match in [(["x=0"], "not understood"), (["u=5"], "out of range"), ([(0, 0)], "three integers"),
                       ([(2, 0, 0)], "out of range"), (np.zeros(5, bool), "shape")]:
        with pytest.raises(ValueError, match=match):
            resolve_frozen(bad, counts)


@pytest.mark.parametrize("kwargs,match", [
    (dict(frozen=["u=0", "u=1"]), "all control points are frozen"),
    (dict(tolerance=0.0), "tolerance must be > 0"),
    (dict(tolerance=-1.0), "infeasible"),
    (dict(tolerance=Tolerance(np.full(100, 0.2), 1.0)), "lower limit > 0"),
    (dict(tolerance=np.ones(7)), "limits have 7 values"),
    (dict(normals="zero"), "zero length"),
    (dict(normals="short"), "normals for"),
    (dict(mode="rss"), "unknown mode"),
    (dict(objective="max_sum"), "unknown objective"),
    (dict(eta=0.0), "eta must be"),
    (dict(max_radius=-1.0), "max_radius"),
    (dict(tolerance=Tolerance.symmetric(1.0).excluding(np.ones(100, bool))), "excludes every point"),
])
def test_bad_input_raises_clear_value_error(kwargs, match):
    rng = np.random.default_rng(5)
    pts = rng.random((100, 3)) * 10
    N = np.tile([0.0, 0.0, 1.0], (100, 1))
    env = Envelope.around(pts, counts=(2, 2, 2))
    if kwargs.get("normals") == "zero":
        N = N.copy()
        N[4] = 0.0
        kwargs.pop("normals")
    elif kwargs.get("normals") == "short":
        N = N[:50]
        kwargs.pop("normals")
    tol = kwargs.pop("tolerance", 1.0)
    with pytest.raises(ValueError, match=match):
        solve_radii(env, pts, N, tol, **kwargs)


def test_scalar_tolerance_errors_at_construction():
    with pytest.raises(ValueError, match="lower limit > 0"):
        Tolerance(0.2, 1.0)
    with pytest.raises(ValueError, match="NaN"):
        Tolerance.symmetric(np.nan)
    with pytest.raises(ValueError, match="tolerance must be > 0"):
        Tolerance.profile(0.0)


def test_correlated_statistical_zones_are_optimal_and_hold_the_per_point_rate(plate):
    from core.sampling.sampler import Sampler, correlation_matrix
    part, N, env = plate
    C = correlation_matrix(env.control_points(), 60.0)
    W = dense(env.weights(part.vertices))
    ind = solve_radii(env, part.vertices, N, 1.0, mode="statistical", eta=2.0, max_radius=10.0)
    cor = solve_radii(env, part.vertices, N, 1.0, mode="statistical", eta=2.0, max_radius=10.0, correlation=C)
    assert cor.status == "optimal"
    q = np.einsum("vj,jk,vk->v", W * cor.radii, C, W * cor.radii)
    assert np.sqrt(q).max() <= 1.0 * (1 + 1e-9)
    # better than the independent radii scaled down until they are feasible
    scale = 1.0 / np.sqrt(np.einsum("vj,jk,vk->v", W * ind.radii, C, W * ind.radii)).max()
    assert cor.objective_value > np.log(scale * ind.radii).sum() + 1.0
    # optimality against a brute-force solver on the same convex problem (caps as bounds)
    from scipy.optimize import minimize

    def cons(y):
        r = np.exp(y)
        return 1.0 - np.einsum("vj,jk,vk->v", W * r, C, W * r)

    sol = minimize(lambda y: -np.sum(y), np.log(cor.radii) - 0.05, jac=lambda y: -np.ones_like(y),
                   method="SLSQP", bounds=[(None, np.log(10.0))] * env.g,
                   constraints=[{"type": "ineq", "fun": cons}], options={"maxiter": 300, "ftol": 1e-12})
    assert cons(sol.x).min() > -1e-6                                  # the brute-force point is feasible
    assert -sol.fun <= cor.objective_value + 1e-5                     # and no better than ours
    assert cor.objective_value - (-sol.fun) < 1e-3
    # Monte Carlo with correlated sampling: the binding vertices leave at the two-sided rate
    Q = 100_000
    X = Sampler(cor.radii, eta=2.0, truncate=False, seed=7, correlation=C).draw(Q)
    p = 2 * stats.norm.sf(2.0)
    se = np.sqrt(p * (1 - p) / Q)
    for s in np.unique(np.concatenate([b[:1] for b in cor.binding if len(b)]))[:3]:
        d = X @ N[s] @ W[s]                    # (Q, g) . N_s -> per control point, then weights
        assert abs(np.mean(np.abs(d) > 1.0) - p) < 4 * se
    with pytest.raises(ValueError, match="max_min"):
        solve_radii(env, part.vertices, N, 1.0, mode="statistical", objective="max_min", correlation=C)
