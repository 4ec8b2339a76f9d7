"""Closed-form per-vertex statistics against textbook Gaussian expressions."""

from math import erf, sqrt

import numpy as np
import pytest

from core import StudyConfig, hinge_plate, run_study


def phi(x):
    return 0.5 * (1 + erf(x / sqrt(2)))


@pytest.fixture(scope="module")
def part():
    return hinge_plate(spacing=4.0)


def textbook(res, correlation_length=0.0, reference_rows=None):
    """v_s = sum_JK sigma_J sigma_K C_JK a_sJ . a_sK, written out plainly."""
    sigma = res.radii / res.config.zones.eta
    a = reference_rows if reference_rows is not None else \
        np.asarray(res.weights)[:, :, None] * res.normals[:, None, :]
    P = res.envelope.control_points()
    if correlation_length > 0:
        d2 = ((P[:, None, :] - P[None, :, :]) ** 2).sum(-1)
        C = np.exp(-d2 / correlation_length**2)
    else:
        C = np.eye(len(P))
    G = np.einsum("sjc,skc->sjk", a, a)                     # a_sJ . a_sK
    return np.sqrt(np.einsum("j,k,jk,sjk->s", sigma, sigma, C, G))


@pytest.mark.parametrize("corr,reference", [(0.0, "nominal"), (60.0, "nominal"), (0.0, "best_fit"),
                                            (45.0, "best_fit")])
def test_exact_std_and_exceedance_are_the_textbook_gaussian_ones(part, corr, reference):
    cfg = StudyConfig.from_dict({
        "tolerance": {"lower": -0.6, "upper": 0.9, "regions": [{"group": "flange", "lower": -0.3, "upper": 0.5}]},
        "zones": {"mode": "statistical"}, "reference": {"mode": reference},
        "sampling": {"samples": 400, "variants": 2, "correlation_length": corr}})
    res = run_study(cfg, part.vertices, part.faces, part.groups)
    assert res.mc.statistics == "exact" and res.summary()["statistics"] == "exact"
    rows = None if reference == "nominal" else res.reference.rows(res.weights, res.normals, res.vertices)
    std = textbook(res, corr, rows)
    np.testing.assert_allclose(res.mc.dev_std, std, rtol=1e-12, atol=1e-15)
    lo, up = res.limits.lower, res.limits.upper
    expected = np.array([phi(l / s) + (1 - phi(u / s)) for l, u, s in zip(lo, up, std)])
    np.testing.assert_allclose(res.mc.exceed_prob, expected, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(res.mc.cp, (up - lo) / (6 * std), rtol=1e-12)
    np.testing.assert_allclose(res.mc.cpk, np.minimum(up, -lo) / (3 * std), rtol=1e-12)
    np.testing.assert_array_equal(res.mc.dev_mean, 0.0)
    assert "exceed_prob_sampled" in res.bundle().arrays


def test_sampled_exceedance_agrees_within_its_binomial_interval(part):
    cfg = StudyConfig.from_dict({"zones": {"mode": "statistical", "eta": 2.0},
                                 "sampling": {"samples": 20000, "variants": 0}})
    res = run_study(cfg, part.vertices, part.faces, part.groups)
    check = res.summary()["statistics_check"]
    # neighbouring vertices move together, so the share inside is noisy (0.90-0.98 over seeds)
    assert check["samples"] == 20000 and check["inside_binomial_interval"] >= 0.85
    from scipy import stats
    p_all = res.mc.exceed_prob
    order = np.argsort(-np.nan_to_num(p_all))
    picks = [order[0]] + list(np.flatnonzero(np.nan_to_num(p_all) > 0.005)[::97][:11])   # spread over the part
    for v in picks:
        p, k = p_all[v], round(res.mc.exceed_prob_sampled[v] * 20000)
        assert stats.binom.ppf(0.0005, 20000, p) <= k <= stats.binom.isf(0.0005, 20000, p), (v, p, k)
    hi = np.nan_to_num(p_all) > 0.01
    assert res.mc.exceed_prob_sampled[hi].sum() / p_all[hi].sum() == pytest.approx(1.0, abs=0.05)


def test_truncated_uniform_and_worst_case_stay_monte_carlo_with_a_standard_error(part):
    for sampling, zones in (({}, {"mode": "worst_case"}), ({"method": "uniform"}, {"mode": "statistical"}),
                            ({"truncate": True}, {"mode": "statistical"})):
        cfg = StudyConfig.from_dict({"zones": zones, "sampling": {"samples": 300, "variants": 1, **sampling}})
        res = run_study(cfg, part.vertices, part.faces, part.groups)
        assert res.summary()["statistics"] == "monte_carlo"
        se = res.bundle().arrays["exceed_prob_se"]
        p = res.mc.exceed_prob
        np.testing.assert_allclose(se, np.sqrt(np.nan_to_num(p * (1 - p)) / 300))


@pytest.mark.parametrize("reference", ["nominal", "best_fit"])
def test_operations_to_the_limit_reach_rho_one_for_every_pattern(part, reference):
    from core.sampling import operations as ops
    cfg = StudyConfig.from_dict({"tolerance": {"lower": -0.4, "upper": 0.7}, "reference": {"mode": reference},
                                 "sampling": {"samples": 100, "variants": 1}})
    res = run_study(cfg, part.vertices, part.faces, part.groups)
    W, N, X, lim = res.weights, res.normals, res.vertices, res.limits
    for kind in ops.PATTERNS:
        U = ops.pattern(res.envelope, kind, frozen=res.zones.frozen)
        d_unit = res.reference.deviations(W, N, X, U[None])[:, 0]
        if np.abs(d_unit).max() < 1e-9:                          # rigid in this reference (bend on 2 points)
            with pytest.raises(ValueError, match="rigid motion"):
                ops.limit_amplitude(d_unit, lim.lower, lim.upper, lim.required)
            continue
        a = ops.limit_amplitude(d_unit, lim.lower, lim.upper, lim.required)
        D, amps = ops.operation_variants(U, res.radii, 7, a)
        d = res.reference.deviations(W, N, X, D)                 # the variants themselves, not the scaling
        ratio = np.where(d >= 0, d / lim.upper[:, None], d / lim.lower[:, None])
        rho = np.max(ratio[lim.required], axis=0)
        assert rho.max() == pytest.approx(1.0, abs=1e-9), kind
        assert np.all(rho <= 1 + 1e-9)
        zone = ops.max_amplitude(U, res.radii)
        outside = ops.outside_zones(U, res.radii, a, res.envelope)
        assert bool(outside) == (a > zone * (1 + 1e-9))          # beyond the zones exactly when a exceeds them


def test_the_sweep_includes_the_study_envelope_and_its_six_neighbours():
    from core.validation import sweep
    cfg = StudyConfig.from_dict({"envelope": {"counts": [3, 4, 3], "basis": "nurbs", "degree": [2, 2, 2],
                                              "knots": [[], [0.5], []], "weights": [1.0 + 0.01 * i for i in range(36)]}})
    specs = sweep.study_envelopes(cfg.envelope)
    assert [s["role"] for s in specs] == ["study"] + ["neighbour"] * 6
    assert specs[0]["knots"] == [[], [0.5], []] and len(specs[0]["weights"]) == 36
    assert sorted(tuple(s["counts"]) for s in specs[1:]) == sorted(
        [(2, 4, 3), (4, 4, 3), (3, 3, 3), (3, 5, 3), (3, 4, 2), (3, 4, 4)])
    assert all(d <= c - 1 for s in specs[1:] for d, c in zip(s["degree"], s["counts"]))
    part = hinge_plate(spacing=8.0)
    from core import vertex_normals
    rows = sweep.resolution_sweep(part.vertices, vertex_normals(part.vertices, part.faces), 1.0,
                                  envelopes=sweep.around_study(cfg.envelope, 3), samples=50)
    assert [r["role"] for r in rows[:7]] == ["study"] + ["neighbour"] * 6
    assert rows[0]["counts"] == [3, 4, 3] and rows[0]["basis"] == "nurbs"
    two = sweep.study_envelopes(StudyConfig().envelope)        # counts 2 x 3 x 4: no 1-point neighbour
    assert len(two) == 6 and (1, 3, 4) not in [tuple(s["counts"]) for s in two]
