"""Envelope: frame, local coordinates, deformation, sensitivity, bad input."""

import numpy as np
import pytest
import scipy.sparse as sp

from core.envelope.volume import FLAT_PADDING, Envelope


def dense(W):
    return W.toarray() if sp.issparse(W) else W


def random_part(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return rng.random((n, 3)) * [150.0, 90.0, 25.0] + [-20.0, 5.0, 1.0]


@pytest.mark.parametrize("kw", [
    dict(counts=(2, 3, 4)),
    dict(counts=(6, 5, 4)),
    dict(counts=(6, 7, 5), basis="bspline", degree=3),
    dict(counts=(6, 7, 5), basis="bspline", degree=(1, 2, 3), knots=([0.2, 0.7, 0.9, 0.95], None, [0.3])),
])
def test_linear_precision_rest_net_reproduces_points(kw):
    pts = random_part()
    env = Envelope.around(pts, padding=0.03, **kw)
    W = env.weights(pts)
    np.testing.assert_allclose(W @ env.control_points(), pts, atol=1e-10)


@pytest.mark.parametrize("basis", ["bezier", "bspline", "nurbs"])
def test_uniform_displacement_is_translation(basis):
    pts = random_part()
    kw = {} if basis == "bezier" else dict(degree=2)
    w = None if basis != "nurbs" else np.random.default_rng(1).uniform(0.5, 2, 5 * 5 * 5)
    env = Envelope.around(pts, counts=(5, 5, 5), basis=basis, weights=w, **kw)
    shift = np.array([0.3, -1.2, 2.5])
    moved = env.deform(pts, np.tile(shift, (env.g, 1)))
    np.testing.assert_allclose(moved - pts, np.broadcast_to(shift, pts.shape), atol=1e-12)


def test_deform_accepts_grid_shape_and_matches_weight_product():
    pts = random_part(100)
    env = Envelope.around(pts, counts=(3, 3, 4))
    dP = np.random.default_rng(2).normal(size=(3, 3, 4, 3))
    a = env.deform(pts, dP)
    b = pts + env.weights(pts) @ dP.reshape(-1, 3)
    np.testing.assert_allclose(a, b, atol=1e-12)
    # control_points moves with the same displacement
    np.testing.assert_allclose(env.control_points(dP) - env.control_points(), dP.reshape(-1, 3))


def test_bspline_locality_points_outside_support_do_not_move():
    pts = random_part(2000)
    env = Envelope.around(pts, counts=(8, 8, 8), basis="bspline", degree=2)
    J = env.index(1, 2, 3)
    dP = np.zeros((env.g, 3))
    dP[J] = [1.0, 2.0, -1.0]
    moved = env.deform(pts, dP)
    uvw = env.local_coords(pts)
    # support of basis function i of degree p: [t_i, t_{i+p+1}]
    inside = np.ones(len(pts), dtype=bool)
    for axis, i in enumerate((1, 2, 3)):
        b = env.bases[axis]
        inside &= (uvw[:, axis] > b.knots[i]) & (uvw[:, axis] < b.knots[i + b.degree + 1])
    assert np.any(inside) and np.any(~inside)
    np.testing.assert_array_equal(moved[~inside], pts[~inside])
    assert np.all(np.linalg.norm(moved[inside] - pts[inside], axis=1) > 0)


def test_sensitivity_is_weight_times_identity_and_matches_finite_difference():
    pts = random_part(50)
    env = Envelope.around(pts, counts=(3, 4, 3))
    J = 17
    S = env.sensitivity(pts, J)
    assert S.shape == (50, 3, 3)
    h = 1e-3
    for c in range(3):
        dP = np.zeros((env.g, 3))
        dP[J, c] = h
        fd = (env.deform(pts, dP) - pts) / h
        np.testing.assert_allclose(S[:, :, c], fd, atol=1e-9)
    np.testing.assert_allclose(env.influence(pts, J), dense(env.weights(pts))[:, J])


def test_aabb_frame_padding_zero_is_bounding_box():
    pts = random_part()
    env = Envelope.around(pts, padding=0.0)
    np.testing.assert_allclose(env.origin, pts.min(0))
    np.testing.assert_allclose(env.size, np.ptp(pts, axis=0))
    np.testing.assert_array_equal(env.axes, np.eye(3))
    uvw = env.local_coords(pts)
    assert uvw.min() == 0.0 and uvw.max() == 1.0


def test_padding_inflates_each_face_by_fraction_of_largest_side():
    pts = random_part()
    env = Envelope.around(pts, padding=0.1)
    largest = np.ptp(pts, axis=0).max()
    np.testing.assert_allclose(env.size, np.ptp(pts, axis=0) + 0.2 * largest)


def test_flat_sheet_gets_padded_axis():
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.random(200) * 100, rng.random(200) * 40, np.full(200, 7.0)])
    env = Envelope.around(pts, counts=(3, 3, 2), padding=0.0)
    assert env.size[2] == pytest.approx(2 * FLAT_PADDING * np.ptp(pts[:, 0]), rel=1e-9)
    uvw = env.local_coords(pts)
    np.testing.assert_allclose(uvw[:, 2], 0.5)
    W = env.weights(pts)
    np.testing.assert_allclose(W @ env.control_points(), pts, atol=1e-10)


def test_oriented_frame_on_rotated_part():
    rng = np.random.default_rng(5)
    local = rng.random((500, 3)) * [120.0, 50.0, 10.0]
    a, b = 0.6, -0.4
    Rz = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    R = Rz @ Rx
    pts = local @ R.T + [10.0, 20.0, 30.0]
    env = Envelope.around(pts, counts=(4, 3, 2), frame="oriented", padding=0.0)
    np.testing.assert_allclose(env.axes @ env.axes.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(env.axes) == pytest.approx(1.0)
    # the box along the principal axes is (nearly) the part's own box, smaller than the AABB
    assert np.prod(env.size) < 0.9 * np.prod(Envelope.around(pts, padding=0.0).size)
    np.testing.assert_allclose(np.sort(env.size)[::-1], np.ptp(local, axis=0)[[0, 1, 2]], rtol=0.05)
    uvw = env.local_coords(pts)
    assert uvw.min() >= 0 and uvw.max() <= 1
    np.testing.assert_allclose(env.weights(pts) @ env.control_points(), pts, atol=1e-9)
    shift = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(env.deform(pts, np.tile(shift, (env.g, 1))) - pts, np.tile(shift, (500, 1)), atol=1e-12)


def test_points_outside_raise_or_clamp():
    pts = random_part()
    env = Envelope.around(pts, padding=0.0)
    far = pts[:3] + [0.0, 0.0, 50.0]
    with pytest.raises(ValueError, match="outside the envelope"):
        env.weights(far)
    W = env.weights(far, outside="clamp")
    np.testing.assert_allclose(env.local_coords(far, outside="clamp")[:, 2], 1.0)
    np.testing.assert_allclose(W.sum(1), 1.0)


def test_round_trip_dict():
    pts = random_part()
    env = Envelope.around(pts, counts=(5, 4, 6), basis="nurbs", degree=2,
                          weights=np.random.default_rng(0).uniform(0.5, 2, 120), frame="oriented")
    env2 = Envelope.from_dict(env.to_dict())
    np.testing.assert_array_equal(dense(env.weights(pts)), dense(env2.weights(pts)))
    np.testing.assert_allclose(env.control_points(), env2.control_points())


def test_index_and_ijk():
    env = Envelope.around(random_part(), counts=(2, 3, 4))
    assert env.index(1, 2, 3) == (1 * 3 + 2) * 4 + 3 == 23
    np.testing.assert_array_equal(env.ijk(23), [1, 2, 3])


@pytest.mark.parametrize("points,kw,match", [
    (np.zeros((0, 3)), {}, "empty"),
    (np.array([[0, 0, 0], [1, np.nan, 0]]), {}, "NaN"),
    (np.ones((5, 2)), {}, r"shape \(N, 3\)"),
    (np.ones((5, 3)), {}, "zero size"),
    (None, dict(counts=(1, 3, 4)), "at least 2"),
    (None, dict(counts=(2, 3)), "three integers"),
    (None, dict(counts=(2, 3, 4), degree=2), "Bezier basis has degree"),
    (None, dict(counts=(4, 4, 4), basis="bspline", degree=4), "degree 4 is not valid"),
    (None, dict(counts=(5, 4, 4), basis="bspline", degree=2, knots=([0.6, 0.4], None, None)), "non-decreasing"),
    (None, dict(basis="spline"), "unknown basis"),
    (None, dict(frame="obb"), "unknown frame"),
    (None, dict(padding=-0.1), "padding"),
    (None, dict(counts=(2, 2, 2), basis="nurbs", weights=np.r_[np.ones(7), -1.0]), "> 0"),
    (None, dict(counts=(2, 2, 2), basis="nurbs", weights=np.ones(5)), "shape"),
])
def test_bad_input_raises_value_error(points, kw, match):
    pts = random_part(20) if points is None else points
    with pytest.raises(ValueError, match=match):
        Envelope.around(pts, **kw)


def test_bad_displacements():
    pts = random_part(20)
    env = Envelope.around(pts)
    with pytest.raises(ValueError, match="shape"):
        env.deform(pts, np.zeros((5, 3)))
    with pytest.raises(ValueError, match="NaN"):
        env.deform(pts, np.full((env.g, 3), np.nan))
    with pytest.raises(ValueError, match="out of range"):
        env.influence(pts, env.g)
