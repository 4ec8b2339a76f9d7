"""Stage II sampling: distributions, reproducibility, correlation, bad input."""

import numpy as np
import pytest
from scipy import stats

from core.sampling.sampler import Sampler, chi3_cdf, chi3_ppf, correlation_matrix

RADII = np.array([0.5, 1.0, 2.0, 0.0, 1.5])


def test_same_seed_same_variants_and_chunking_does_not_matter():
    for method in ("gaussian", "uniform", "sobol"):
        a = Sampler(RADII, method=method, seed=7).draw(300)
        s = Sampler(RADII, method=method, seed=7)
        b = np.concatenate([s.draw(100), s.draw(17), s.draw(183)])
        np.testing.assert_array_equal(a, b)
        c = Sampler(RADII, method=method, seed=8).draw(300)
        assert not np.allclose(a, c)


def test_truncated_gaussian_stays_in_balls_with_the_right_radial_law():
    eta = 3.0
    X = Sampler(RADII, eta=eta, truncate=True, seed=1).draw(40_000)
    length = np.linalg.norm(X, axis=2)
    assert np.all(length <= RADII * (1 + 1e-12))
    np.testing.assert_array_equal(X[:, 3], 0.0)           # frozen point never moves
    sigma = RADII[1] / eta
    # |dP| / sigma ~ chi_3 conditioned on <= eta
    ks = stats.kstest(length[:, 1] / sigma, lambda x: chi3_cdf(np.minimum(x, eta)) / chi3_cdf(eta))
    assert ks.pvalue > 1e-3
    direction = X[:, 2] / length[:, 2, None]
    assert np.abs(direction.mean(axis=0)).max() < 0.02     # isotropic


def test_untruncated_gaussian_is_normal_with_sigma_r_over_eta():
    X = Sampler(RADII, eta=2.0, truncate=False, seed=2).draw(50_000)
    for J in (0, 2):
        sigma = RADII[J] / 2.0
        for c in range(3):
            ks = stats.kstest(X[:, J, c] / sigma, "norm")
            assert ks.pvalue > 1e-3
    assert np.linalg.norm(X[:, 2], axis=1).max() > RADII[2]  # not truncated


def test_uniform_in_ball():
    X = Sampler(RADII, method="uniform", seed=3).draw(40_000)
    rel = np.linalg.norm(X[:, 1], axis=1) / RADII[1]
    assert rel.max() <= 1.0
    assert stats.kstest(rel, lambda x: np.clip(x, 0, 1) ** 3).pvalue > 1e-3


@pytest.mark.parametrize("dist", ["gaussian", "uniform"])
def test_sobol_has_the_same_distribution(dist):
    X = Sampler(RADII, method="sobol", distribution=dist, truncate=True, seed=4).draw(8192)
    Y = Sampler(RADII, method=dist, truncate=True, seed=4).draw(8192)
    for J in (0, 4):
        a, b = np.linalg.norm(X[:, J], axis=1), np.linalg.norm(Y[:, J], axis=1)
        assert stats.ks_2samp(a, b).pvalue > 1e-3


def test_correlation_reproduces_the_kernel_and_keeps_marginals():
    P = np.array([[0.0, 0, 0], [10.0, 0, 0], [40.0, 0, 0], [100.0, 0, 0]])
    C = correlation_matrix(P, 20.0)
    np.testing.assert_allclose(C[0, 1], np.exp(-0.25))
    r = np.ones(4)
    X = Sampler(r, eta=1.0, truncate=False, seed=5, correlation=C).draw(60_000)
    emp = np.corrcoef(X[:, :, 0].T)
    np.testing.assert_allclose(emp, C, atol=0.02)
    Xt = Sampler(r, eta=3.0, truncate=True, seed=5, correlation=C).draw(20_000)
    assert np.linalg.norm(Xt, axis=2).max() <= 1.0 + 1e-12
    assert np.corrcoef(Xt[:, 0, 0], Xt[:, 1, 0])[0, 1] > 0.5
    assert correlation_matrix(P, 0.0) is None


def test_chi3_closed_forms_match_scipy():
    x = np.linspace(0, 7, 71)
    np.testing.assert_allclose(chi3_cdf(x), stats.chi(3).cdf(x), atol=1e-14)
    p = np.linspace(0.001, chi3_cdf(3.0) - 1e-9, 200)
    np.testing.assert_allclose(chi3_ppf(p, 3.0), stats.chi(3).ppf(p), atol=1e-10)


@pytest.mark.parametrize("kwargs,match", [
    (dict(method="latin"), "unknown sampling method"),
    (dict(method="gaussian", distribution="uniform"), "use method='sobol'"),
    (dict(distribution="cauchy", method="sobol"), "unknown distribution"),
    (dict(eta=0.0), "eta"),
    (dict(radii=[1.0, -1.0]), "radii"),
    (dict(radii=[1.0, 1.0], correlation=[[1.0, 2.0], [2.0, 1.0]]), "positive semi-definite"),
    (dict(radii=[1.0, 1.0], correlation=np.eye(3)), "shape"),
])
def test_bad_sampler_input(kwargs, match):
    radii = kwargs.pop("radii", RADII)
    with pytest.raises(ValueError, match=match):
        Sampler(radii, **kwargs)
    with pytest.raises(ValueError, match="correlation_length"):
        correlation_matrix(np.zeros((2, 3)), -1.0)


def test_any_chunk_order_or_worker_gives_the_same_samples():
    from core.sampling.sampler import block_size
    s = Sampler(RADII, seed=9)
    B = block_size(len(RADII))
    Q = 2 * B + 123
    whole = s.draw(Q)
    # blocks drawn alone, in reverse order (as independent workers would)
    parts = {b: Sampler(RADII, seed=9).block(b) for b in (2, 0, 1)}
    again = np.concatenate([parts[b] for b in range(3)])[:Q]
    np.testing.assert_array_equal(whole, again)
    # and chunked draws crossing block boundaries
    s2 = Sampler(RADII, seed=9)
    chunks = np.concatenate([s2.draw(n) for n in (B - 5, 10, B, 118)])
    np.testing.assert_array_equal(whole, chunks)
    assert block_size(24) == 1024 and block_size(1000) == 256 and block_size(10 ** 6) == 64


def test_a_small_eta_keeps_the_exact_truncated_law_by_quantiles():
    eta = 0.4                                              # rejection would accept 1 %: quantiles instead
    X = Sampler(RADII, eta=eta, truncate=True, seed=3).draw(20_000)
    sigma = RADII[2] / eta
    length = np.linalg.norm(X[:, 2], axis=1)
    assert length.max() <= RADII[2] * (1 + 1e-12)
    ks = stats.kstest(length / sigma, lambda x: chi3_cdf(np.minimum(x, eta)) / chi3_cdf(eta))
    assert ks.pvalue > 1e-3
