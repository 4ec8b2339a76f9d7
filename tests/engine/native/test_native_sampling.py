"""The compiled rejection of the truncated Gaussian (core/native/sampling.c) against a plain
computation and against numpy's path: the same flagged points and the same samples, bit for bit,
whatever the chunking, on both paths (the compiled passes over numpy's draw, numpy alone); and
the typed wrappers refuse arrays the kernels would misread."""

import numpy as np
import pytest

from core import native
from core.geometry.mesh import squared_norms
from core.native.kernels import KernelArgumentError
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
    count = lib.scale(Z, sigma3, limit, flat)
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
    count = native.reject_kernel().replace(len(work), work, fresh, Z, np.repeat(sigma, 3), limit)
    np.testing.assert_array_equal(work[:count], want_idx)
    assert idx[1] in set(work[:count]) and idx[0] not in set(work[:count])
    assert np.array_equal(Z.reshape(-1, 3), want)      # bit for bit; the points not listed untouched


@pytest.mark.parametrize("eta", [1.3, 2.0, 3.0])
def test_samples_are_numpys_bit_for_bit_whatever_the_chunking(eta, monkeypatch):
    radii = np.linspace(0.0, 2.0, 40)                  # the first point frozen
    runs = {}
    for path in ("passes", "numpy"):
        if path == "numpy":
            monkeypatch.setenv("PSE_NATIVE", "0")
        s = Sampler(radii, eta=eta, truncate=True, seed=11)
        assert s._reject and s.path == {"passes": "numpy's draw, then the compiled rejection passes (pse_reject_scale)",
                                        "numpy": "numpy (rejection)"}[path]
        whole = s.draw(3000)                           # whole blocks straight into the output
        s2 = Sampler(radii, eta=eta, truncate=True, seed=11)
        pieces = np.concatenate([s2.draw(k) for k in (1, 700, 1024, 300, 975)])
        s3 = Sampler(radii, eta=eta, truncate=True, seed=11)
        blocks = np.concatenate([s3.block(b) for b in range(3)])[:3000]
        assert np.array_equal(whole, pieces) and np.array_equal(whole, blocks)
        runs[path] = whole
    monkeypatch.undo()
    assert np.array_equal(runs["passes"].view(np.uint64), runs["numpy"].view(np.uint64))
    X = runs["passes"]
    assert np.all(np.linalg.norm(X, axis=2) <= radii[None, :] * (1 + 1e-12))   # every sample in its ball
    assert np.all(X[:, 0] == 0.0)


def test_the_wrappers_refuse_arrays_the_kernels_would_misread():
    lib = native.reject_kernel()
    n, g = 4, 3
    Z, sigma3, idx = np.zeros((n, g, 3)), np.ones(3 * g), np.empty(n * g, dtype=np.int64)
    assert lib.scale(Z, sigma3, 9.0, idx) == 0
    for args, message in (((Z.astype(np.float32), sigma3, 9.0, idx), "dtype float32"),
                          ((np.zeros((n, 3, g)).transpose(0, 2, 1), sigma3, 9.0, idx), "C-contiguous"),
                          ((Z, np.ones(3 * g + 1), 9.0, idx), "sigma3: shape"),
                          ((Z, sigma3, 9.0, idx[:5]), "room for 12 indices")):
        with pytest.raises(KernelArgumentError, match=message):
            lib.scale(*args)
    frozen = Z.copy()
    frozen.flags.writeable = False
    with pytest.raises(KernelArgumentError, match="read-only"):
        lib.scale(frozen, sigma3, 9.0, idx)
    with pytest.raises(KernelArgumentError, match="point indices"):
        lib.replace(1, np.array([n * g], dtype=np.int64), np.zeros((1, 3)), Z, sigma3, 9.0)
    area = native.area_kernel()
    with pytest.raises(KernelArgumentError, match="tris: dtype int32"):
        area.area_normals(np.zeros((1, 3), dtype=np.int32), np.zeros((3, 3)), None, np.zeros((1, 3)),
                          np.zeros((3, 3)), None, -1.0, None)
    with pytest.raises(KernelArgumentError, match=r"bucket: shape \(3,\)"):
        native.orient_kernel().pairs(3, 3, np.array([0, 1, 2], dtype=np.int32), np.array([0, 3], dtype=np.int32),
                                     None, np.empty(3, dtype=np.int64), np.zeros(3, dtype=np.int32),
                                     np.zeros(4, dtype=np.int64))
