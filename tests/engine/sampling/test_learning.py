"""Learning from a batch: mean, covariance and modes of fitted control moves,
and the sampler that draws from them."""

import numpy as np
import pytest

from core import Envelope, hinge_plate
from core.sampling.learned import LearnedSampler, learn, load_model, outside_zones_share
from core.sampling.operations import pattern


def true_modes(env, W=None):
    """Three modes from smooth operation patterns (bend, twist, punch), orthonormal in control space,
    or (given W) as shapes: orthonormal displacement fields W m with unit RMS over the vertices."""
    P = np.stack([pattern(env, k).ravel() for k in ("bend", "twist", "punch")], axis=1)
    if W is None:
        return np.linalg.qr(P)[0].T.reshape(3, env.g, 3)
    A = np.kron(W, np.eye(3)) / np.sqrt(len(W))                # shape images, RMS over the vertices
    _, Rm = np.linalg.qr(A @ P)
    return (P @ np.linalg.inv(Rm)).T.reshape(3, env.g, 3)


@pytest.fixture(scope="module", params=["control", "shape"])
def batch(request):
    part = hinge_plate(spacing=4.0)
    env = Envelope.around(part.vertices, (2, 3, 4), padding=0.02)
    W = env.weights(part.vertices) if request.param == "shape" else None
    modes = true_modes(env, W)
    sigma = np.array([1.0, 0.4, 0.15])     # distinct enough that 40 parts separate them (cos > 0.95 at 3 sigma)
    rng = np.random.default_rng(11)
    n = 40
    a = rng.normal(size=(n, 3)) * sigma
    mean = 0.05 * modes[0]
    D = mean[None] + np.einsum("nk,kgc->ngc", a, modes)
    return env, W, modes, sigma ** 2 / np.sum(sigma ** 2), D


def _cos(W, a, b):
    if W is not None:
        a, b = W @ a, W @ b
    a, b = np.ravel(a), np.ravel(b)
    return abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b))


def test_forty_parts_give_the_three_modes_and_their_shares(batch):
    env, W, modes, shares, D = batch
    model = learn(D, weights=W)
    assert model.modes.shape[1:] == (env.g, 3) and model.cov.shape == (3 * env.g, 3 * env.g)
    np.testing.assert_allclose(np.linalg.norm(model.modes.reshape(len(model.modes), -1), axis=1), 1.0, atol=1e-12)
    for k in range(3):
        assert _cos(W, model.modes[k], modes[k]) > 0.95, k
        assert abs(model.explained[k] - shares[k]) < 0.10, (k, model.explained[k], shares[k])
    np.testing.assert_allclose(model.mean, D.mean(axis=0), atol=1e-12)
    np.testing.assert_allclose(model.cov, np.cov(D.reshape(len(D), -1), rowvar=False), atol=1e-12)


def test_the_sampler_draws_the_learned_distribution(batch, tmp_path):
    env, W, modes, shares, D = batch
    model = learn(D)
    model.save(tmp_path / "learn.npz")
    back = load_model(tmp_path / "learn.npz", env.g)
    S = LearnedSampler(back, seed=3)
    X = np.concatenate([S.draw(20000), S.draw(20000)]).reshape(40000, -1)
    np.testing.assert_allclose(X.mean(axis=0), model.mean.ravel(), atol=0.02)
    np.testing.assert_allclose(np.cov(X, rowvar=False), model.cov, atol=0.03)
    again = LearnedSampler(back, seed=3).draw(40000).reshape(40000, -1)
    np.testing.assert_allclose(again, X, rtol=0, atol=1e-12)     # a continuing, seeded stream
    assert outside_zones_share(LearnedSampler(back, 1), np.full(env.g, 1e3)) == 0.0
    assert outside_zones_share(LearnedSampler(back, 1), np.full(env.g, 1e-6)) == 1.0
    with pytest.raises(ValueError, match="learned for 24 control points; this envelope has 30"):
        load_model(tmp_path / "learn.npz", 30)
    with pytest.raises(ValueError, match="not found"):
        load_model(tmp_path / "none.npz", env.g)
    with pytest.raises(ValueError, match="at least 2"):
        learn(D[:1])
