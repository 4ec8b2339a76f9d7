"""Scan fitting: a scan is matched point to surface, optionally registered and
trimmed, and the verdict is right for a full scan, a half-density scan, a scan of one side, noise,
a rigidly misplaced scan (with registration) and an unrelated part — on the demo part and on a
second shape."""

import numpy as np
import pytest

from core import Envelope, Sampler, hinge_plate, solve_radii, vertex_normals
from core.geometry.mesh import triangulate
from core.validation.fitting import fit_measured
from core.validation.scan_fit import closest_on_triangles, rotation


def curved_sheet(n=30, size=120.0):
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, 0.6 * size, n), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), (6.0 * np.sin(x / size * np.pi) + 0.04 * y).ravel()])
    idx = np.arange(n * n).reshape(n, n)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    return V, np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


@pytest.fixture(scope="module", params=["hinge", "sheet"])
def case(request):
    if request.param == "hinge":
        part = hinge_plate(spacing=2.5)
        X, F = part.vertices, part.faces
    else:
        X, F = curved_sheet()
    N = vertex_normals(X, F)
    env = Envelope.around(X, (2, 3, 4) if request.param == "hinge" else (4, 3, 2), padding=0.02)
    W = env.weights(X)
    zones = solve_radii(env, X, N, 1.0, max_radius=10.0, weights=W)
    inside = Sampler(zones.radii, seed=3).draw(1)[0] * 0.8
    rng = np.random.default_rng(7)
    u = rng.normal(size=inside.shape)
    beyond = 3.0 * zones.radii[:, None] * u / np.linalg.norm(u, axis=1, keepdims=True)   # 3x every zone
    return request.param, X, F, N, env, W, zones, inside, beyond


def sample_surface(X, F, per_area, rng):
    """Points uniformly on the triangles of the mesh (``per_area`` points per mm^2)."""
    T, _ = triangulate(F, len(X))
    a, b, c = X[T[:, 0]], X[T[:, 1]], X[T[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    n = rng.poisson(area * per_area)
    t = np.repeat(np.arange(len(T)), n)
    r1, r2 = rng.random(len(t)), rng.random(len(t))
    s = np.sqrt(r1)
    return (1 - s)[:, None] * a[t] + (s * (1 - r2))[:, None] * b[t] + (s * r2)[:, None] * c[t]


def scan_of(X, F, W, dP, per_area=0.25, noise=0.005, seed=0):
    rng = np.random.default_rng(seed)
    Y = X + W @ dP
    pts = sample_surface(Y, F, per_area, rng)
    return pts + rng.normal(scale=noise, size=pts.shape)


def fit(case, scan, **kw):
    name, X, F, N, env, W, zones, *_ = case
    return fit_measured(env, X, N, scan, zones.radii, W, faces=F, limit_mm=1.0, **kw)


def test_closest_points_on_triangles_against_brute_force():
    rng = np.random.default_rng(0)
    A, B, C = (rng.normal(size=(400, 3)) for _ in range(3))
    P = rng.normal(scale=2.0, size=(400, 3))
    Q, bary = closest_on_triangles(P, A, B, C)
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    assert bary.min() >= -1e-12
    # brute force: the closest of many points sampled on each triangle (and its edges) is not closer
    u = np.linspace(0, 1, 61)
    uu, vv = np.meshgrid(u, u)
    keep = uu + vv <= 1 + 1e-12
    grid = np.column_stack([1 - uu[keep] - vv[keep], uu[keep], vv[keep]])
    for i in range(0, 400, 23):
        cand = grid[:, :1] * A[i] + grid[:, 1:2] * B[i] + grid[:, 2:] * C[i]
        assert np.linalg.norm(P[i] - Q[i]) <= np.min(np.linalg.norm(cand - P[i], axis=1)) + 1e-9


def test_full_and_half_density_scans(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    for density in (0.25, 0.12):
        good = fit(case, scan_of(X, F, W, inside, per_area=density))
        assert good.verdict == "captured", (name, density, good.reason)
        assert good.coverage > 0.95 and good.matched_points > 0.95 * len(scan_of(X, F, W, inside, density))
        d_fit = np.einsum("vc,vc->v", N, W @ good.displacements)
        d_true = np.einsum("vc,vc->v", N, W @ inside)
        assert np.sqrt(np.mean((d_fit - d_true) ** 2)) < 0.02          # the shape, along the normal
        bad = fit(case, scan_of(X, F, W, beyond, per_area=density))
        assert bad.verdict == "not captured" and not bad.captured, (name, density, bad.reason)
        assert "beyond" in bad.reason and bad.violations


def test_a_scan_of_one_side_judges_what_it_sees(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    mid = 0.5 * (X[:, 0].min() + X[:, 0].max())
    for dP, expected in ((inside, "captured"), (beyond, "not captured")):
        scan = scan_of(X, F, W, dP)
        side = scan[scan[:, 0] < mid]
        f = fit(case, side)
        assert f.verdict == expected, (name, expected, f.reason)
        assert 0.3 < f.coverage < 0.7 and "of the part the scan covers" in f.reason
        assert f.residual_max_mm < 5.0                                  # never "exceeded by 747 mm"
    sliver = scan_of(X, F, W, inside)
    sliver = sliver[sliver[:, 0] < X[:, 0].min() + 0.15 * np.ptp(X[:, 0])]
    f = fit(case, sliver)
    assert f.verdict == "insufficient coverage" and not f.captured and "needed to judge" in f.reason


def test_coverage_falls_as_a_scan_gets_sparser_and_a_too_sparse_one_says_so(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    scan = scan_of(X, F, W, inside)
    order = np.random.default_rng(5).permutation(len(scan))           # each sparser scan a subset of the last
    shares = []
    for keep in (len(scan), 200, 60, 3):
        f = fit(case, scan[order[:keep]])
        shares.append(f.coverage)
    assert shares == sorted(shares, reverse=True) and shares[0] > 0.95 and shares[-1] < 0.3, (name, shares)
    assert f.verdict == "insufficient coverage" and not f.captured
    assert "3 points on the part" in f.reason and "too sparse to judge" in f.reason


def test_noise_does_not_change_the_verdict(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    f = fit(case, scan_of(X, F, W, inside, noise=0.02), noise_mm=0.02)
    assert f.verdict == "captured", (name, f.reason)
    assert f.residual_rms_mm == pytest.approx(0.02, rel=0.35)
    assert fit(case, scan_of(X, F, W, beyond, noise=0.02), noise_mm=0.02).verdict == "not captured"


def registered(points, f):
    r = f.registration
    return (points - r["centre_mm"]) @ rotation(np.radians(r["rotation_deg"])).T + r["centre_mm"] + \
        r["translation_mm"]


def test_a_misplaced_scan_is_registered(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    scan = scan_of(X, F, W, inside)
    c = scan.mean(axis=0)
    R = rotation(np.radians(0.5) * np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]))
    moved = (scan - c) @ R.T + c + np.array([0.6, -0.5, 0.6245])           # 1 mm and 0.5 deg
    f = fit(case, moved, register=True)
    assert f.verdict == "captured", (name, f.reason)
    assert f.residual_rms_mm < 0.02
    if name == "hinge":            # the flange and the holes fix every rigid motion
        assert f.registration["angle_deg"] == pytest.approx(0.5, abs=0.06)
        # The registration takes the misplacement (and the variant's own rigid part, which the scan in
        # place registers to as well): both bring the scan to the same place.
        placed = fit(case, scan, register=True)
        np.testing.assert_allclose(registered(moved, f), registered(scan, placed), atol=0.02)


    unregistered = fit(case, moved)
    assert unregistered.residual_rms_mm > f.residual_rms_mm


def test_an_unrelated_part_is_never_captured(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    lo, hi = X.min(axis=0), X.max(axis=0)
    rng = np.random.default_rng(5)
    n = 6000
    if name == "hinge":            # a flat 150 x 100 plate where the web is
        other = np.column_stack([rng.uniform(lo[0], lo[0] + 150, n), rng.uniform(lo[1], lo[1] + 100, n),
                                 np.full(n, lo[2])])
    else:                          # a plate of similar size, tilted and flat where the sheet is curved
        x = rng.uniform(lo[0], hi[0], n)
        other = np.column_stack([x, rng.uniform(lo[1], hi[1], n), lo[2] + 0.02 * (x - lo[0])])
    for register in (False, True):
        f = fit(case, other, register=register)
        assert f.verdict in ("not this part", "not captured", "insufficient coverage"), (name, register, f.reason)
        assert not f.captured


def test_corresponding_vertices_only_when_asked(case):
    name, X, F, N, env, W, zones, inside, beyond = case
    moved = X + W @ inside
    f = fit(case, moved, correspondence="vertices")
    assert f.mode == "vertices" and f.verdict == "captured"
    f = fit(case, moved)                            # same count, taken as a scan by default
    assert f.mode == "scan" and f.verdict == "captured"
    with pytest.raises(ValueError, match="corresponding vertices need"):
        fit(case, moved[:-5], correspondence="vertices")
