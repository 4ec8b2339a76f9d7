"""Deviation references (best fit, locators) and measures, against independent formulas."""

import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import optimize, stats

from core import Envelope, StudyConfig, hinge_plate, run_study, solve_radii, vertex_normals
from core.geometry.parts import hinge_mate
from core.reference.datums import best_fit, locators, resolve_points
from core.reference.measures import out_of_spec_text, ray_gap

ROOT = Path(__file__).resolve().parents[3]
GAP = ROOT / "presets" / "hinge_plate_gap.toml"
LOCATORS = tomllib.loads(GAP.read_text())["reference"]["locators"]


@pytest.fixture(scope="module")
def plate():
    part = hinge_plate(spacing=6.0)
    return part, vertex_normals(part.vertices, part.faces)


def bernstein_weights(env, X):
    """W by a plain Bernstein formula, independent of the engine's basis code."""
    from math import comb
    uvw = ((X - env.origin) @ env.axes.T) / env.size
    cols = []
    for i in range(env.counts[0]):
        for j in range(env.counts[1]):
            for k in range(env.counts[2]):
                b = 1.0
                for n, idx, t in zip(env.counts, (i, j, k), uvw.T):
                    b = b * comb(n - 1, idx) * t**idx * (1 - t) ** (n - 1 - idx)
                cols.append(b)
    return np.stack(cols, axis=1)


def independent_rows(mode, env, X, N, locs=None):
    """a_sJ (V, g, 3) from first principles: the rigid motion of each unit control move,
    fitted by least squares (best fit) or solved from the locators, removed."""
    W = bernstein_weights(env, X)
    V, g = W.shape
    out = np.zeros((V, g, 3))
    for J in range(g):
        for c in range(3):
            dP = np.zeros((g, 3))
            dP[J, c] = 1.0
            u = W @ dP                                        # displacement of every vertex
            d = np.einsum("vc,vc->v", u, N)
            if mode == "best_fit":
                G = np.hstack([N, np.cross(X, N)])
                theta = np.linalg.lstsq(G, d, rcond=None)[0]
            else:
                P = np.array([l["point"] for l in locs])
                M = np.array([l["direction"] for l in locs])
                up = bernstein_weights(env, P) @ dP
                H = np.hstack([M, np.cross(P, M)])
                theta = np.linalg.solve(H, np.einsum("ic,ic->i", up, M))
            rigid = theta[:3] + np.cross(theta[3:], X)
            out[:, J, c] = d - np.einsum("vc,vc->v", rigid, N)
    return out


def reference_of(mode, env, X, N, part):
    W = env.weights(X)
    if mode == "best_fit":
        return best_fit(W, N, X, np.ones(len(X), bool))
    return locators(env, resolve_points(LOCATORS, X, N, part.groups))


@pytest.mark.parametrize("mode", ["best_fit", "locators"])
def test_a_rigid_motion_of_the_control_net_gives_zero_deviation(plate, mode):
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 3, 4), padding=0.02)
    ref = reference_of(mode, env, X, N, part)
    rng = np.random.default_rng(1)
    P = env.control_points()
    for _ in range(3):
        t, w = rng.normal(size=3), 0.01 * rng.normal(size=3)
        dP = t + np.cross(w, P)                             # a small rigid motion of the whole net
        d = ref.deviations(env.weights(X), N, X, dP[None])[:, 0]
        assert np.abs(d).max() < 1e-9
        # and it is not zero in the nominal reference
        assert np.abs(np.einsum("vc,vc->v", env.weights(X) @ dP, N)).max() > 1e-3


@pytest.mark.parametrize("mode", ["best_fit", "locators"])
def test_reference_rows_equal_the_first_principles_construction(plate, mode):
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 2, 3), padding=0.02)
    ref = reference_of(mode, env, X, N, part)
    locs = resolve_points(LOCATORS, X, N, part.groups)
    np.testing.assert_allclose(ref.rows(env.weights(X), N, X), independent_rows(mode, env, X, N, locs), atol=1e-10)


@pytest.mark.parametrize("mode", ["best_fit", "locators", "restrained"])
def test_deviations_without_rows_equal_the_rows_applied(plate, mode):
    """``deviations`` (free deviation less the removed motion's, never forming the rows) against
    the rows contracted with the moves, for rigid references and a restrained one (synthetic fixture
    fields: any S gives the same identity)."""
    from core.reference.datums import restrained
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 3, 4), padding=0.02)
    W = env.weights(X)
    if mode == "restrained":
        fixture = [{"point": X[i], "direction": np.array(d, float), "vertex": i, "name": f"f{i}", "kind": "locator",
                    "snap_mm": 0.0} for i, d in zip((0, 40, 400), ([0, 0, 1], [0, 0, 1], [1, 0, 0]))]
        S = np.random.default_rng(4).normal(size=(len(fixture), len(X), 3))
        ref = restrained(env, fixture, S, N)
    else:
        ref = reference_of(mode, env, X, N, part)
    D = np.random.default_rng(5).normal(scale=0.3, size=(4, env.g, 3))
    want = np.einsum("sjc,kjc->sk", ref.rows(W, N, X), D)
    np.testing.assert_allclose(ref.deviations(W, N, X, D), want, rtol=0, atol=1e-11)
    basis = ref.correction_basis(X, N)                 # one variant from its shift (the live edit's way)
    for k in range(len(D)):
        np.testing.assert_allclose(ref.deviation_of(W @ D[k], N, D[k], basis), want[:, k], rtol=0, atol=1e-11)
    with pytest.raises(ValueError, match="correction basis"):
        ref.deviation_of(W @ D[0], N, D[0])
    if mode == "restrained":                       # the normal part of the restrained fields, too
        U = ref.restrained_displacements(W, D)
        np.testing.assert_allclose(np.einsum("kvc,vc->vk", U, N), want, rtol=0, atol=1e-11)


def test_the_locator_points_of_every_variant_sit_on_their_nominal_positions(plate):
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 3, 4), padding=0.02)
    locs = resolve_points(LOCATORS, X, N, part.groups)
    ref = locators(env, locs)
    rng = np.random.default_rng(2)
    for _ in range(20):
        dP = rng.normal(scale=0.5, size=(env.g, 3))
        theta = np.einsum("ajc,jc->a", ref.theta, dP)
        for l in locs:
            p, m = l["point"], l["direction"]
            u = env.deform(p[None], dP, outside="clamp")[0] - p          # the variant's move at the locator
            back = u - (theta[:3] + np.cross(theta[3:], p))              # after the fixture's rigid motion
            assert abs(back @ m) < 1e-9


def test_a_scheme_that_leaves_a_rigid_motion_free_is_refused_naming_it(plate):
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 3, 4), padding=0.02)
    no_x = [dict(l) for l in LOCATORS]
    no_x[5] = {"point": [0.0, 40.0, 0.0], "direction": "y"}            # the x locator turned along y
    with pytest.raises(ValueError, match=r"leaves a rigid motion free: translation along \[1, 0, 0\]"):
        locators(env, resolve_points(no_x, X, N, part.groups))
    same_x = [dict(l) for l in LOCATORS]
    same_x[4] = {"point": [30.0, 90.0, 5.0], "direction": "y"}         # both y locators at x = 30
    with pytest.raises(ValueError, match="leaves a rigid motion free: rotation about the axis along"):
        locators(env, resolve_points(same_x, X, N, part.groups))
    with pytest.raises(ValueError, match="at least 6 locators"):
        locators(env, resolve_points(LOCATORS[:5], X, N, part.groups))


@pytest.mark.parametrize("mode", ["best_fit", "locators"])
def test_worst_case_zones_are_feasible_and_as_large_as_an_independent_optimizer(plate, mode):
    part, N = plate
    X = part.vertices
    env = Envelope.around(X, (2, 2, 3), padding=0.02)
    ref = reference_of(mode, env, X, N, part)
    zones = solve_radii(env, X, N, 1.0, max_radius=10.0, reference=ref)
    B = np.linalg.norm(independent_rows(mode, env, X, N, resolve_points(LOCATORS, X, N, part.groups)), axis=2)
    assert np.max(B @ zones.radii) <= 1.0 + 1e-9                        # every move in the balls conforms
    # an independent optimizer (SLSQP) of the same log-volume problem
    res = optimize.minimize(lambda r: -np.sum(np.log(r)), np.full(env.g, 0.05), jac=lambda r: -1 / r,
                            constraints=[{"type": "ineq", "fun": lambda r: 1.0 - B @ r, "jac": lambda r: -B}],
                            bounds=[(1e-6, 10.0)] * env.g, method="SLSQP", options={"maxiter": 500, "ftol": 1e-12})
    assert np.max(B @ res.x) <= 1.0 + 1e-6
    assert np.sum(np.log(zones.radii)) >= np.sum(np.log(res.x)) - 1e-6


def test_statistical_measure_std_matches_the_closed_form():
    part = hinge_plate(spacing=4.0)
    cfg = StudyConfig.from_toml(GAP, samples=20000, variants=0).with_overrides(mode="statistical")
    res = run_study(cfg, part.vertices, part.faces, part.groups)
    N = res.normals
    locs = resolve_points(LOCATORS, res.vertices, N, part.groups)
    sigma = res.radii / cfg.zones.eta
    for i, m in enumerate(res.measures):
        # a_J of the measure from first principles: m . (move at p - the fixture's rigid motion at p)
        a = np.zeros((res.envelope.g, 3))
        P = np.array([l["point"] for l in locs])
        M = np.array([l["direction"] for l in locs])
        H = np.hstack([M, np.cross(P, M)])
        for J in range(res.envelope.g):
            for c in range(3):
                dP = np.zeros((res.envelope.g, 3))
                dP[J, c] = 1.0
                up = bernstein_weights(res.envelope, P) @ dP
                theta = np.linalg.solve(H, np.einsum("ic,ic->i", up, M))
                u = bernstein_weights(res.envelope, m.point[None])[0] @ dP
                a[J, c] = m.direction @ (u - theta[:3] - np.cross(theta[3:], m.point))
        closed = np.sqrt(np.sum(sigma**2 * np.sum(a**2, axis=1)))
        got = res.measure_summary[m.name]["std"]
        assert got == pytest.approx(closed, rel=0.03), m.name


def test_measure_statistics_are_the_textbook_ones():
    part = hinge_plate(spacing=4.0)
    cfg = StudyConfig.from_toml(GAP, samples=3000, variants=2)
    cfg.measures[0]["usl"] = 0.05                                       # make some go out of spec
    cfg = StudyConfig.from_dict(cfg.to_dict())
    res = run_study(cfg, part.vertices, part.faces, part.groups)
    values = res.bundle().arrays["measure_values"]
    assert values.shape == (3000, 3)
    for i, (name, s) in enumerate(res.measure_summary.items()):
        x = values[:, i]
        mu, sd = x.mean(), x.std(ddof=1)
        lsl, usl = cfg.measures[i]["lsl"], cfg.measures[i]["usl"]
        assert s["mean"] == pytest.approx(mu) and s["std"] == pytest.approx(sd)
        assert s["cp"] == pytest.approx((usl - lsl) / (6 * sd))
        assert s["cpk"] == pytest.approx(min(usl - mu, mu - lsl) / (3 * sd))
        k = int(np.sum((x < lsl) | (x > usl)))
        assert s["out_of_spec"] == k / 3000 and s["ppm"] == pytest.approx(1e6 * k / 3000)
        lo = 0.0 if k == 0 else stats.beta.ppf(0.025, k, 3000 - k + 1)
        hi = stats.beta.ppf(0.975, k + 1, 3000 - k)
        assert s["out_of_spec_ci95"] == pytest.approx([lo, hi])
        text = out_of_spec_text(s)
        if k == 0:     # an upper bound, never "0 ppm": 1 - 0.025^(1/Q), the beta quantile at k = 0
            assert text == f"none of 3000 out: below {1e6 * (1 - 0.025 ** (1 / 3000)):.0f} ppm (95 %)"
        else:
            assert text == f"{1e6 * k / 3000:.0f} ppm out (95 % CI {1e6 * lo:.0f}-{1e6 * hi:.0f})"
        shares = [c["share"] for c in s["contributors"]["control_points"]]
        assert all(0 <= v <= 1 for v in shares) and shares == sorted(shares, reverse=True)
    assert res.measure_summary["bead_top"]["out_of_spec"] > 0
    assert any(m["out_of_spec"] == 0 for m in res.measure_summary.values())       # both texts are met


def test_the_gap_preset_runs_on_the_demo_part_with_its_built_in_mate():
    part = hinge_plate(spacing=4.0)
    res = run_study(StudyConfig.from_toml(GAP, samples=500, variants=3), part.vertices, part.faces, part.groups)
    s = res.summary()
    assert s["reference"]["mode"] == "locators" and len(s["reference"]["locators"]) == 6
    assert set(s["measures"]) == {"bead_top", "flange_corner", "gap_door_inner"}
    gap = s["measures"]["gap_door_inner"]
    assert gap["kind"] == "gap" and gap["nominal"] == pytest.approx(2.0, abs=1e-6)
    mate = hinge_mate()
    assert ray_gap([75.0, 90.0, 18.0], [0, 1, 0], mate.vertices, mate.faces) == pytest.approx(2.0, abs=1e-6)
    with pytest.raises(ValueError, match="does not meet the mating surface"):
        ray_gap([75.0, 90.0, 18.0], [0, -1, 0], mate.vertices, mate.faces)
    assert res.mc.yield_ == 1.0                                        # worst case: every variant conforms


@pytest.mark.parametrize("edit,match", [
    (lambda d: d["measures"][0].update(lsl=1.0), "need lsl < usl"),
    (lambda d: d["measures"][1].update(name="bead_top"), "used twice"),
    (lambda d: d["measures"][0].update(colour="red"), "unknown key 'colour'"),
    (lambda d: d["measures"][0].pop("usl"), "needs 'usl'"),
    (lambda d: d["measures"][0].update(direction="sideways"), "direction must be 'normal'"),
    (lambda d: d["reference"].update(locators=d["reference"]["locators"][:4]), "at least 6 locators"),
    (lambda d: d["reference"]["locators"][0].pop("point"), "needs one of 'point"),
    (lambda d: d["reference"].update(mode="cmm"), "reference.mode must be one of"),
])
def test_bad_references_and_measures_are_clear_errors(edit, match):
    data = tomllib.loads(GAP.read_text())
    edit(data)
    with pytest.raises(ValueError, match=match):
        StudyConfig.from_dict(data)


def test_the_preset_round_trips_through_toml():
    cfg = StudyConfig.from_toml(GAP)
    assert StudyConfig.from_dict(tomllib.loads(cfg.to_toml())).to_dict() == cfg.to_dict()
