"""Bases: Bernstein, B-spline, NURBS against independent formulas and properties."""

import itertools
from math import comb

import numpy as np
import pytest
import scipy.sparse as sp

from core.envelope import basis
from core.envelope.volume import Envelope


def plain_bernstein(x, p):
    """B_i^p(x) = C(p, i) x^i (1 - x)^(p - i), written out."""
    return np.stack([comb(p, i) * x**i * (1 - x) ** (p - i) for i in range(p + 1)], axis=1)


def cox_de_boor(x, knots, p, i):
    """Textbook recursion, for checking only (scalar x)."""
    if p == 0:
        last = knots[i + 1] == knots[-1] and x == knots[-1] and knots[i] < knots[i + 1]
        return 1.0 if (knots[i] <= x < knots[i + 1]) or last else 0.0
    out = 0.0
    if knots[i + p] > knots[i]:
        out += (x - knots[i]) / (knots[i + p] - knots[i]) * cox_de_boor(x, knots, p - 1, i)
    if knots[i + p + 1] > knots[i + 1]:
        out += (knots[i + p + 1] - x) / (knots[i + p + 1] - knots[i + 1]) * cox_de_boor(x, knots, p - 1, i + 1)
    return out


@pytest.mark.parametrize("count", range(2, 11))
def test_bernstein_equals_plain_formula(count):
    x = np.r_[0.0, np.linspace(0, 1, 57)[1:-1], 1.0, np.random.default_rng(count).random(40)]
    got = basis.bernstein(count).matrix(x)
    np.testing.assert_allclose(got, plain_bernstein(x, count - 1), rtol=0, atol=1e-12)


@pytest.mark.parametrize("count,degree", [(c, d) for c in range(2, 11) for d in range(1, 6) if d < c])
def test_bspline_partition_nonnegative_and_textbook(count, degree):
    b = basis.bspline(count, degree)
    x = np.r_[np.linspace(0, 1, 41), np.random.default_rng(0).random(20)]
    M = b.matrix(x)
    assert M.shape == (len(x), count)
    assert np.all(M >= 0)
    np.testing.assert_allclose(M.sum(axis=1), 1.0, atol=1e-13)
    ref = np.array([[cox_de_boor(xi, b.knots, degree, i) for i in range(count)] for xi in x[:15]])
    np.testing.assert_allclose(M[:15], ref, atol=1e-12)


def test_bspline_with_given_knots_full_and_interior():
    interior = [0.1, 0.15, 0.6]
    b1 = basis.bspline(6, 2, interior)
    b2 = basis.bspline(6, 2, np.r_[[0, 0, 0], interior, [1, 1, 1]])
    np.testing.assert_array_equal(b1.knots, b2.knots)
    x = np.linspace(0, 1, 30)
    np.testing.assert_allclose(b1.matrix(x).sum(1), 1.0, atol=1e-13)


def test_bspline_without_interior_knots_is_bernstein():
    x = np.linspace(0, 1, 33)
    np.testing.assert_allclose(basis.bspline(5, 4).matrix(x), plain_bernstein(x, 4), atol=1e-12)


@pytest.mark.parametrize("bad,match", [
    (dict(count=1, degree=1), "at least 2"),
    (dict(count=4, degree=4), "degree 4 is not valid"),
    (dict(count=4, degree=0), "degree 0 is not valid"),
    (dict(count=5, degree=2, knots=[0.7, 0.3]), "non-decreasing"),
    (dict(count=5, degree=2, knots=[0.3, np.nan]), "NaN"),
    (dict(count=5, degree=2, knots=[0.3]), "interior knots or the full vector"),
    (dict(count=5, degree=2, knots=[0.0, 0.5]), "strictly inside"),
    (dict(count=6, degree=1, knots=[0.5, 0.5, 0.5, 0.5]), "repeated"),
])
def test_bspline_bad_input(bad, match):
    with pytest.raises(ValueError, match=match):
        basis.bspline(**bad)


def _cube_points(n=300, seed=1):
    return np.random.default_rng(seed).random((n, 3)) * [100.0, 60.0, 20.0] + [5.0, -3.0, 2.0]


ALL_BASES = [
    dict(counts=(2, 3, 4), basis="bezier"),
    dict(counts=(6, 6, 6), basis="bezier"),
    dict(counts=(10, 3, 2), basis="bezier"),
    dict(counts=(5, 6, 4), basis="bspline", degree=2),
    dict(counts=(8, 7, 10), basis="bspline", degree=(3, 1, 5)),
    dict(counts=(4, 5, 6), basis="nurbs", degree=2,
         weights=np.random.default_rng(3).uniform(0.3, 3.0, 120)),
]


@pytest.mark.parametrize("kw", ALL_BASES)
def test_tensor_weights_partition_and_nonnegative(kw):
    pts = _cube_points()
    env = Envelope.around(pts, padding=0.0, **kw)
    W = env.weights(pts)
    W = W.toarray() if sp.issparse(W) else W
    assert W.shape == (len(pts), env.g)
    assert W.min() >= 0
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-12)


def test_tensor_weights_match_triple_product_with_flat_index():
    pts = _cube_points(50)
    env = Envelope.around(pts, counts=(3, 4, 5), padding=0.0)
    uvw = env.local_coords(pts)
    W = env.weights(pts)
    l, m, n = 2, 3, 4
    Bu, Bv, Bw = plain_bernstein(uvw[:, 0], l), plain_bernstein(uvw[:, 1], m), plain_bernstein(uvw[:, 2], n)
    for i, j, k in itertools.product(range(l + 1), range(m + 1), range(n + 1)):
        J = (i * (m + 1) + j) * (n + 1) + k
        np.testing.assert_allclose(W[:, J], Bu[:, i] * Bv[:, j] * Bw[:, k], atol=1e-12)


def test_local_basis_is_sparse_and_global_is_dense():
    pts = _cube_points()
    assert isinstance(Envelope.around(pts, counts=(4, 4, 4)).weights(pts), np.ndarray)
    W = Envelope.around(pts, counts=(7, 7, 7), basis="bspline", degree=2).weights(pts)
    assert sp.issparse(W)
    assert W.nnz <= len(pts) * 27
    # a local basis of few control points (60 % of each row non-zero) is dense: sparse would be slower
    few = Envelope.around(pts, counts=(2, 3, 5), basis="bspline", degree=(1, 2, 2), knots=[[], [], [0.25, 0.6]])
    dense = few.weights(pts)
    assert isinstance(dense, np.ndarray)
    np.testing.assert_allclose(dense, few.weights(pts, sparse=True).toarray(), atol=1e-15)


def test_nurbs_with_unit_weights_equals_bspline():
    pts = _cube_points()
    kw = dict(counts=(5, 4, 6), degree=(2, 3, 2), padding=0.01)
    Wb = Envelope.around(pts, basis="bspline", **kw).weights(pts, sparse=True).toarray()
    Wn = Envelope.around(pts, basis="nurbs", weights=np.ones(120), **kw).weights(pts, sparse=True).toarray()
    np.testing.assert_allclose(Wn, Wb, atol=1e-14)


def test_nurbs_weight_pulls_influence():
    pts = _cube_points()
    kw = dict(counts=(4, 4, 4), basis="nurbs", degree=2)
    w = np.ones(64)
    w[21] = 5.0
    W1 = Envelope.around(pts, **kw).weights(pts, sparse=True).toarray()
    W5 = Envelope.around(pts, weights=w, **kw).weights(pts, sparse=True).toarray()
    touched = W1[:, 21] > 0
    assert np.all(W5[touched, 21] > W1[touched, 21])
    # Rational basis formula, written out.
    ref = W1 * w / (W1 * w).sum(1, keepdims=True)
    np.testing.assert_allclose(W5, ref, atol=1e-14)


@pytest.mark.parametrize("counts", [(2, 2, 2), (4, 3, 2), (8, 8, 8), (3, 9, 5)])
def test_bezier_weights_equal_the_plain_bernstein_product(counts, monkeypatch):
    """The dense Bezier path (closed-form rows, built a block of points at a time) against the
    Bernstein product written out, at more points than one block, with the cube's faces."""
    from math import comb

    from core.envelope import basis
    rng = np.random.default_rng(3)
    uvw = rng.random((20_000, 3))
    uvw[:6] = [[0, 0, 0], [1, 1, 1], [0, 1, 0.5], [1, 0, 0], [0.5, 0.5, 1], [1e-9, 1 - 1e-9, 0.25]]
    bases = tuple(basis.bernstein(c) for c in counts)
    W = basis.tensor_weights(bases, uvw)

    def b(c, x):
        return np.stack([comb(c - 1, i) * x**i * (1 - x) ** (c - 1 - i) for i in range(c)], axis=1)

    plain = np.einsum("ni,nj,nk->nijk", *(b(c, uvw[:, a]) for a, c in enumerate(counts))).reshape(len(uvw), -1)
    assert W.flags.c_contiguous and W.shape == plain.shape
    np.testing.assert_allclose(W, plain, rtol=0, atol=1e-14)
    # numpy's build, with or without its pages touched first (512 MB and up), is the same matrix,
    # bit for bit, as the compiled kernel's (one thread per million weights: two here at g >= 105)
    monkeypatch.setenv("PSE_NATIVE", "0")
    np.testing.assert_array_equal(basis.tensor_weights(bases, uvw), W)
    monkeypatch.setattr(basis, "PREFAULT_BYTES", 0)
    np.testing.assert_array_equal(basis.tensor_weights(bases, uvw), W)
    monkeypatch.delenv("PSE_NATIVE")
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-13)
    # and the same functions as the B-spline design matrix of one span
    for a, c in enumerate(counts):
        vals, cols = bases[a].evaluate(uvw[:, a])
        dm = basis.BSpline.design_matrix(uvw[:, a], bases[a].knots, c - 1).toarray()
        np.testing.assert_allclose(vals, dm, rtol=0, atol=1e-14)
