"""The compiled rejection of the truncated Gaussian (core/native/sampling.c) against a plain
computation and against numpy's path: the same flagged points and the same samples, bit for bit,
whatever the chunking, on each of the three paths (the compiled draw with numpy's normals
reproduced, the compiled passes over numpy's draw, numpy alone)."""

import numpy as np
import pytest

from core import native
from core.sampling import ziggurat
from core.geometry.mesh import squared_norms
from core.sampling.sampler import Sampler

pytestmark = pytest.mark.skipif(native.reject_kernel() is None, reason="no compiled kernels for this machine")


def test_the_pass_flags_the_points_outside_the_ball_and_scales_every_point():
    rng = np.random.default_rng(5)
    n, g, limit = 300, 17, 2.5 ** 2
    Z = rng.standard_normal((n, g, 3))
    Z[0, 0] = [2.5, 0.0, 0.0]                          # on the sphere: |Z|^2 == limit is inside
    Z[1, 3] = [2.5, 0.0, 1e-6]                         # just outside
    Z[2, :] = 0.0                                      # the centre
    # Points on the sphere where the order of the sum decides: (x x + y y) + z z is the one.
    P = rng.standard_normal((4000, 3))
    P *= 2.5 / np.linalg.norm(P, axis=1, keepdims=True)
    x, y, z = P.T
    P = P[((x * x + y * y) + z * z > limit) != (x * x + (y * y + z * z) > limit)][:2 * g]
    assert len(P) == 2 * g
    Z[3:5] = P.reshape(2, g, 3)
    sigma = rng.uniform(0.0, 1.0, g)
    sigma[4] = 0.0                                     # a frozen point
    r2 = (Z[..., 0] * Z[..., 0] + Z[..., 1] * Z[..., 1]) + Z[..., 2] * Z[..., 2]
    want_idx = np.flatnonzero(r2 > limit)
    want = Z * sigma[None, :, None]
    by_numpy = np.flatnonzero(squared_norms(Z) > limit)                     # numpy's path sums the same way
    flat = np.empty(n * g, dtype=np.int64)
    sigma3 = np.repeat(sigma, 3)
    lib = native.reject_kernel()
    count = lib.pse_reject_scale(n, g, Z.ctypes.data, sigma3.ctypes.data, limit, flat.ctypes.data)
    np.testing.assert_array_equal(flat[:count], want_idx)
    np.testing.assert_array_equal(flat[:count], by_numpy)
    assert 1 * g + 3 in set(flat[:count]) and 0 not in set(flat[:count])
    assert np.array_equal(Z, want)                     # bit for bit: one rounding per product


def test_a_round_of_redraws_takes_the_fresh_points_scaled_and_keeps_those_outside_again():
    rng = np.random.default_rng(8)
    n, g, limit = 50, 7, 1.5 ** 2
    Z = rng.standard_normal((n, g, 3))
    before = Z.copy()
    idx = np.sort(rng.choice(n * g, size=60, replace=False)).astype(np.int64)
    fresh = rng.standard_normal((60, 3)) * 1.2
    fresh[0] = [1.5, 0.0, 0.0]                         # on the sphere: inside
    fresh[1] = [0.0, 1.5, 1e-6]                        # just outside
    sigma = rng.uniform(0.1, 1.0, g)
    # the plain computation: every listed point replaced by its fresh vector times its sigma
    want = before.reshape(-1, 3).copy()
    want[idx] = fresh * sigma[idx % g, None]
    x, y, z = fresh.T
    want_idx = idx[(x * x + y * y) + z * z > limit]
    work = idx.copy()
    count = native.reject_kernel().pse_reject_replace(len(work), work.ctypes.data, fresh.ctypes.data, Z.ctypes.data,
                                                      g, np.repeat(sigma, 3).ctypes.data, limit)
    np.testing.assert_array_equal(work[:count], want_idx)
    assert idx[1] in set(work[:count]) and idx[0] not in set(work[:count])
    assert np.array_equal(Z.reshape(-1, 3), want)      # bit for bit; the points not listed untouched


@pytest.mark.parametrize("eta", [1.3, 2.0, 3.0])
def test_samples_are_numpys_bit_for_bit_whatever_the_chunking(eta, monkeypatch):
    radii = np.linspace(0.0, 2.0, 40)                  # the first point frozen
    runs = {}
    assert ziggurat.tables() is not None               # the compiled draw runs here
    for path in ("draw", "passes", "numpy"):
        if path == "passes":
            monkeypatch.setattr(ziggurat, "tables", lambda: None)
        if path == "numpy":
            monkeypatch.setenv("PSE_NATIVE", "0")
        s = Sampler(radii, eta=eta, truncate=True, seed=11)
        assert s._reject and s.path == {"draw": "compiled draw of numpy's normals (pse_reject_draw)",
                                        "passes": "numpy's draw, then the compiled rejection passes (pse_reject_scale)",
                                        "numpy": "numpy (rejection)"}[path]
        whole = s.draw(3000)                           # whole blocks straight into the output
        s2 = Sampler(radii, eta=eta, truncate=True, seed=11)
        pieces = np.concatenate([s2.draw(k) for k in (1, 700, 1024, 300, 975)])
        s3 = Sampler(radii, eta=eta, truncate=True, seed=11)
        blocks = np.concatenate([s3.block(b) for b in range(3)])[:3000]
        assert np.array_equal(whole, pieces) and np.array_equal(whole, blocks)
        runs[path] = whole
    monkeypatch.undo()
    assert np.array_equal(runs["draw"].view(np.uint64), runs["numpy"].view(np.uint64))
    assert np.array_equal(runs["passes"].view(np.uint64), runs["numpy"].view(np.uint64))
    X = runs["draw"]
    assert np.all(np.linalg.norm(X, axis=2) <= radii[None, :] * (1 + 1e-12))   # every sample in its ball
    assert np.all(X[:, 0] == 0.0)


def test_the_compiled_draw_counts_the_redraws_numpy_makes():
    """One block at eta = 1.3 (64 % of the points outside at first: many rounds), drawn by the
    kernel and by numpy from the same stream: the same samples and as many redraws."""
    g, n, eta = 9, 256, 1.3
    sigma = np.linspace(0.1, 1.0, g)
    sigma3 = np.repeat(sigma, 3)
    bg = np.random.PCG64(np.random.SeedSequence(4, spawn_key=(2,)))
    words = ziggurat.pcg64_words(bg)
    rng = np.random.Generator(bg)
    Z = rng.standard_normal((n, g, 3))
    points, redraws = Z.reshape(-1, 3), 0
    idx = np.flatnonzero(squared_norms(Z) > eta ** 2)
    while len(idx):
        redraws += len(idx)
        points[idx] = rng.standard_normal((len(idx), 3))
        idx = idx[squared_norms(points[idx]) > eta ** 2]
    want = Z * sigma[None, :, None]
    got = np.empty((n, g, 3))
    room = np.empty(n * g, dtype=np.int64)
    count = native.reject_kernel().pse_reject_draw(n, g, got.ctypes.data, sigma3.ctypes.data, eta ** 2,
                                                   words.ctypes.data, *ziggurat.tables().args(), room.ctypes.data)
    assert count == redraws > n * g
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
    assert np.array_equal(words, ziggurat.pcg64_words(bg))      # the stream left where numpy left it
