"""Streaming Monte Carlo analysis against brute force, closed forms and properties."""

import numpy as np
import pytest
from scipy import stats

from core import Envelope, Tolerance, deviations, hinge_plate, solve_radii, vertex_normals
from core.analysis.monte_carlo import (
    calibration_factor,
    clopper_pearson,
    monte_carlo,
    riskiest_vertices,
    variance_shares,
)
from core.sampling.sampler import Sampler


@pytest.fixture(scope="module")
def setup():
    part = hinge_plate(spacing=3.0)
    V = part.vertices
    N = vertex_normals(V, part.faces)
    env = Envelope.around(V, counts=(2, 3, 4), padding=0.02)
    W = env.weights(V)
    return part, V, N, env, W


def brute_force(W, N, limits, X):
    """Full (V, Q) deviations in float64 and the statistics, written out plainly."""
    d = deviations(W, N, X)                                   # (V, Q)
    req = limits.required
    up = limits.upper[:, None]
    lo = limits.lower[:, None]
    ratio = np.where(d >= 0, d / up, d / lo)[req]
    rho = ratio.max(axis=0)
    exceed = ((d > up) | (d < lo)).mean(axis=1)
    return d, rho, exceed


def test_worst_case_every_sample_conforms_and_rho_matches_stored_displacements(setup):
    part, V, N, env, W = setup
    res = solve_radii(env, V, N, 1.0, max_radius=10.0, weights=W)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    mc = monte_carlo(W, N, lim, Sampler(res.radii, eta=3.0, truncate=True, seed=0), 3000, keep=40)
    assert np.all(mc.rho <= 1.0)
    assert mc.yield_ == 1.0
    d = deviations(W, N, mc.displacements)
    np.testing.assert_allclose(mc.rho[:40], np.abs(d).max(axis=0), rtol=1e-5)
    # uniform sampling reaches further into the zones, still conforming
    mcu = monte_carlo(W, N, lim, Sampler(res.radii, method="uniform", seed=0), 3000)
    assert np.all(mcu.rho <= 1.0) and mcu.rho.max() > mc.rho.max()


def test_statistics_equal_brute_force_with_asymmetric_and_excluded_points(setup):
    part, V, N, env, W = setup
    n = len(V)
    rng = np.random.default_rng(0)
    lower = -rng.uniform(0.3, 0.8, n)
    upper = rng.uniform(0.4, 1.0, n)
    required = np.ones(n, bool)
    required[::7] = False
    tol = Tolerance(lower, upper, required)
    lim = tol.resolve(n)
    res = solve_radii(env, V, N, tol, mode="statistical", max_radius=10.0, weights=W)
    Q = 700
    mc = monte_carlo(W, N, lim, Sampler(res.radii * 1.3, eta=3.0, truncate=False, seed=1), Q,
                     keep=Q, chunk=128, vertex_block=333)
    d, rho, exceed = brute_force(W, N, lim, mc.displacements)
    np.testing.assert_allclose(mc.rho, rho, rtol=2e-5)
    assert 0 < mc.yield_ < 1
    np.testing.assert_allclose(mc.dev_mean, d.mean(axis=1), atol=1e-9)
    np.testing.assert_allclose(mc.dev_std, d.std(axis=1, ddof=1), rtol=1e-4, atol=1e-8)
    np.testing.assert_allclose(mc.dev_min, d.min(axis=1), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(mc.dev_max, d.max(axis=1), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(mc.exceed_prob[required], exceed[required], atol=1.5 / Q)
    assert np.all(np.isnan(mc.exceed_prob[~required]))
    sd = d.std(axis=1, ddof=1)
    cp = (upper - lower) / (6 * sd)
    cpk = np.minimum(upper - d.mean(1), d.mean(1) - lower) / (3 * sd)
    np.testing.assert_allclose(mc.cp[required], cp[required], rtol=1e-4)
    np.testing.assert_allclose(mc.cpk[required], cpk[required], rtol=1e-4, atol=1e-6)


def test_statistical_exceedance_matches_two_sided_normal_tail_at_binding_vertices(setup):
    part, V, N, env, W = setup
    eta = 2.0
    res = solve_radii(env, V, N, 1.0, mode="statistical", eta=eta, max_radius=10.0, weights=W)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    Q = 60_000
    mc = monte_carlo(W, N, lim, Sampler(res.radii, eta=eta, truncate=False, seed=2), Q)
    p = 2 * stats.norm.sf(eta)
    se = np.sqrt(p * (1 - p) / Q)
    binding = np.unique(np.concatenate([b[:1] for b in res.binding if len(b)]))
    assert len(binding) >= 3
    for s in binding:
        assert abs(mc.exceed_prob[s] - p) < 4 * se, (s, mc.exceed_prob[s], p)
    # and nowhere is the per-point rate violated beyond noise
    assert np.nanmax(mc.exceed_prob) < p + 4 * se
    # per-point guarantee is not per-part: the part-level yield is lower
    assert mc.yield_ < 1 - p


def test_results_do_not_depend_on_chunk_size(setup):
    part, V, N, env, W = setup
    res = solve_radii(env, V, N, 1.0, mode="statistical", max_radius=10.0, weights=W)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    a = monte_carlo(W, N, lim, Sampler(res.radii, truncate=False, seed=3), 2000, keep=5, chunk=2000, vertex_block=100000)
    b = monte_carlo(W, N, lim, Sampler(res.radii, truncate=False, seed=3), 2000, keep=5, chunk=37, vertex_block=211)
    np.testing.assert_allclose(a.rho, b.rho, rtol=1e-5)
    np.testing.assert_array_equal(a.displacements, b.displacements)
    assert a.yield_ == b.yield_
    np.testing.assert_allclose(a.dev_std, b.dev_std, rtol=1e-6)    # float32 tiles, summed in another order
    np.testing.assert_allclose(a.dev_max, b.dev_max, rtol=1e-5)
    assert np.nanmax(np.abs(a.exceed_prob - b.exceed_prob)) <= 1 / 2000


def test_results_do_not_depend_on_the_worker_threads(setup):
    """Tiles are shared out to as many threads as BLAS may use; each vertex block is reduced by one
    thread, so 1, 2 or 3 threads give the same numbers bit for bit (asymmetric, partly required)."""
    from core.analysis.tiles import worker_count
    from core.runtime import threads
    if not threads.available():
        pytest.skip("threadpoolctl is not installed")
    part, V, N, env, W = setup
    n = len(V)
    rng = np.random.default_rng(4)
    required = np.ones(n, bool)
    required[::5] = False
    lim = Tolerance(-rng.uniform(0.3, 0.8, n), rng.uniform(0.4, 1.0, n), required).resolve(n)
    res = solve_radii(env, V, N, 1.0, mode="statistical", max_radius=10.0, weights=W)
    runs = {}
    for t in (1, 2, 3):
        with threads.limited(t):
            assert worker_count(50) == t
            runs[t] = monte_carlo(W, N, lim, Sampler(res.radii * 1.2, truncate=False, seed=5), 1500,
                                  keep=3, chunk=256, vertex_block=97)
    assert 0 < runs[1].yield_ < 1
    for t in (2, 3):
        for name in ("rho", "dev_min", "dev_max", "exceed_prob", "displacements"):
            np.testing.assert_array_equal(getattr(runs[t], name), getattr(runs[1], name), err_msg=name)


def test_sobol_spreads_the_yield_estimate_less_than_plain_monte_carlo(setup):
    part, V, N, env, W = setup
    res = solve_radii(env, V, N, 1.0, mode="statistical", max_radius=10.0, weights=W)
    Wd = np.asarray(W)[::4]
    Nd = N[::4]
    limd = Tolerance.symmetric(1.0).resolve(len(Nd))
    mean_rho = {"gaussian": [], "sobol": []}
    yields = {"gaussian": [], "sobol": []}
    for seed in range(24):
        for method in ("gaussian", "sobol"):
            mc = monte_carlo(Wd, Nd, limd, Sampler(res.radii * 1.15, method=method, truncate=False, seed=seed), 512)
            mean_rho[method].append(np.mean(mc.rho))   # a smooth functional of the variants
            yields[method].append(mc.yield_)           # and the yield itself
    assert np.std(mean_rho["sobol"]) < np.std(mean_rho["gaussian"])
    assert np.std(yields["sobol"]) < np.std(yields["gaussian"])


def test_clopper_pearson_known_values():
    lo, hi = clopper_pearson(0, 100)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 100))
    lo, hi = clopper_pearson(100, 100)
    assert hi == 1.0 and lo == pytest.approx(0.025 ** (1 / 100))
    lo, hi = clopper_pearson(50, 100)
    assert lo == pytest.approx(0.3983, abs=1e-4) and hi == pytest.approx(0.6017, abs=1e-4)


def test_calibration_factor_is_exact_on_the_sample_set():
    rho = np.random.default_rng(4).gamma(5.0, 0.25, size=9999)
    for p in (0.5, 0.9, 0.9973):
        a = calibration_factor(rho, p)
        share = np.mean(a * rho <= 1.0)
        assert share >= p
        assert np.mean(a * 1.0001 * rho <= 1.0) < p + 1.0 / len(rho) + 1e-12
    with pytest.raises(ValueError, match="target_yield"):
        calibration_factor(rho, 1.0)


def test_variance_shares_sum_to_one_and_match_the_independent_closed_form(setup):
    part, V, N, env, W = setup
    res = solve_radii(env, V, N, 1.0, mode="statistical", max_radius=10.0, weights=W)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    mc = monte_carlo(W, N, lim, Sampler(res.radii, truncate=False, seed=5), 20_000)
    idx = riskiest_vertices(mc, lim, 10)
    shares = variance_shares(W, N, mc.cov_x, idx)
    np.testing.assert_allclose(shares.sum(axis=1), 1.0, atol=1e-9)
    Wd = np.asarray(W)[idx]
    expected = Wd**2 * (res.radii / 3.0) ** 2
    expected /= expected.sum(axis=1, keepdims=True)
    np.testing.assert_allclose(shares, expected, atol=0.03)


def test_bad_monte_carlo_input(setup):
    part, V, N, env, W = setup
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    s = Sampler(np.ones(env.g))
    with pytest.raises(ValueError, match="samples must be >= 1"):
        monte_carlo(W, N, lim, s, 0)
    with pytest.raises(ValueError, match="variants kept"):
        monte_carlo(W, N, lim, s, 10, keep=11)


@pytest.mark.parametrize("case", ["full", "frozen", "few_samples", "bspline"])
def test_the_per_vertex_variance_is_the_quadratic_form_of_the_covariance(setup, case):
    """TilePlan.variance against a^T C a in float64, written out: full covariances, frozen points
    (zero rows), fewer samples than coordinates (a singular C), dense and sparse W, blocks of 333
    vertices over two workers."""
    from core.analysis.tiles import TilePlan
    part, V, N, env, W = setup
    if case == "bspline":
        W = Envelope.around(V, counts=(5, 4, 3), padding=0.02, basis="bspline", degree=2).weights(V)
    g = W.shape[1]
    lim = Tolerance.symmetric(0.8).resolve(len(V))
    rng = np.random.default_rng(4)
    X = rng.standard_normal((12 if case == "few_samples" else 800, g, 3)) * rng.uniform(0.2, 2.0, (1, g, 1))
    if case == "frozen":
        X[:, [0, 5, g - 1]] = 0.0
    X = X.reshape(len(X), -1)
    C = np.cov(X, rowvar=False)
    Wd = W.toarray() if hasattr(W, "toarray") else np.asarray(W)
    A = (Wd[:, :, None] * N[:, None, :]).reshape(len(V), -1)
    want = np.einsum("vi,ij,vj->v", A, C, A)
    plan = TilePlan(W, N, lim, vertex_block=333)
    got = plan.variance(C)
    np.testing.assert_allclose(got, want, rtol=2e-5, atol=1e-6 * want.max())


def test_the_blas_thread_limit_holds_every_pool_and_is_lifted_after():
    """core.runtime.threads against threadpoolctl's own scan: every BLAS pool at the limit inside, back after,
    and the kept controller found again once a module is imported (it may bring another BLAS)."""
    import sys
    import types

    from threadpoolctl import threadpool_info

    from core.runtime import threads
    before = [i["num_threads"] for i in threadpool_info()]
    with threads.limited(1):
        assert all(i["num_threads"] == 1 for i in threadpool_info() if i["user_api"] == "blas")
        assert threads.blas_threads() == 1
    assert [i["num_threads"] for i in threadpool_info()] == before
    assert threads.blas_threads() == max(i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas")
    kept = threads._controller()
    assert threads._controller() is kept
    sys.modules["_pse_test_module"] = types.ModuleType("_pse_test_module")
    try:
        assert threads._controller() is not kept
    finally:
        del sys.modules["_pse_test_module"]
