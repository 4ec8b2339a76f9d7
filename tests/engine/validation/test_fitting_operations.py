"""Validation fits, operation patterns and their labels (paper section VIII)."""

import numpy as np
import pytest

from core import Envelope, Sampler, deviations, hinge_plate, solve_radii, vertex_normals
from core.sampling.operations import PATTERNS, label_variants, max_amplitude, operation_variants, pattern
from core.validation.fitting import fit_measured


@pytest.fixture(scope="module")
def setup():
    part = hinge_plate(spacing=2.0)
    X = part.vertices
    N = vertex_normals(X, part.faces)
    env = Envelope.around(X, (2, 3, 4), padding=0.02)
    W = env.weights(X)
    zones = solve_radii(env, X, N, 1.0, max_radius=10.0, weights=W)
    dP = Sampler(zones.radii, seed=3).draw(1)[0] * 0.8          # a known move inside the zones
    return part, X, N, env, W, zones, dP


def normal_shape_error(W, N, a, b):
    """RMS of the difference of two deviation fields: shapes, not control displacements."""
    return float(np.sqrt(np.mean(np.einsum("vc,vc->v", np.asarray(W @ (a - b)), N) ** 2)))


def test_recover_a_known_move_from_corresponding_vertices_within_the_noise(setup):
    part, X, N, env, W, zones, dP = setup
    rng = np.random.default_rng(0)
    measured = X + W @ dP + rng.normal(scale=0.01, size=X.shape)
    fit = fit_measured(env, X, N, measured, zones.radii, W, correspondence="vertices")
    assert fit.mode == "vertices" and fit.captured and not fit.violations
    shape_err = np.sqrt(np.mean(np.sum(np.asarray(W @ (fit.displacements - dP)) ** 2, axis=1)))
    assert shape_err < 0.01                                        # below the measurement noise
    assert fit.residual_rms_mm == pytest.approx(0.01 * np.sqrt(3), rel=0.1)   # what is left is the noise
    assert np.all(np.linalg.norm(fit.displacements, axis=1) <= zones.radii * (1 + 1e-9))


def test_a_move_beyond_the_zones_is_not_captured_and_names_the_violated_zones(setup):
    part, X, N, env, W, zones, dP = setup
    far = dP.copy()
    far[0] = 3.0 * zones.radii[0] * far[0] / np.linalg.norm(far[0])
    fit = fit_measured(env, X, N, X + W @ far, zones.radii, W, correspondence="vertices")
    assert not fit.captured
    assert fit.residual_rms_mm > 3 * fit.free_rms_mm
    assert fit.violations and fit.violations[0]["J"] == 0
    assert 2.0 < fit.violations[0]["ratio"] <= 3.05   # regularized: a weakly determined corner point shrinks a little


def test_scan_with_other_sampling_matched_by_closest_points(setup):
    part, X, N, env, W, zones, dP = setup
    fine = hinge_plate(spacing=0.7)                               # a denser "scan" of the same part
    rng = np.random.default_rng(1)
    scan = fine.vertices + env.weights(fine.vertices) @ dP + rng.normal(scale=0.01, size=fine.vertices.shape)
    scan = scan[rng.permutation(len(scan))]                       # unordered
    fit = fit_measured(env, X, N, scan, zones.radii, W, faces=part.faces)
    assert fit.mode == "scan" and fit.captured
    # Point to surface: the fine scan's points between the coarse model's vertices see its chord error
    # on the bends (a 2 mm chord on a 4 mm radius sags 0.1 mm), which the fit partly follows.
    assert normal_shape_error(W, N, fit.displacements, dP) < 0.02
    assert fit.residual_rms_mm < 0.02


def test_nearest_simulated_variant(setup):
    part, X, N, env, W, zones, dP = setup
    variants = Sampler(zones.radii, seed=4).draw(6)
    variants[4] = dP
    fit = fit_measured(env, X, N, X + W @ dP, zones.radii, W, variants=variants, correspondence="vertices")
    assert fit.nearest_variant == 4 and fit.nearest_variant_rms_mm < 0.01


@pytest.mark.parametrize("measured,match", [
    ("far", "away from the part"),
    ("metres", "mismatched units"),
    ("empty", "empty"),
    ("nan", "NaN"),
])
def test_bad_measurements_get_a_clear_message(setup, measured, match):
    part, X, N, env, W, zones, dP = setup
    M = {"far": X + [500.0, 0.0, 0.0], "metres": X / 1000.0, "empty": np.zeros((0, 3)),
         "nan": np.where(np.arange(len(X))[:, None] == 3, np.nan, X)}[measured]
    with pytest.raises(ValueError, match=match):
        fit_measured(env, X, N, M, zones.radii, W, faces=part.faces)


@pytest.mark.parametrize("kind", PATTERNS)
def test_operation_variants_conform_and_reach_their_zone(setup, kind):
    part, X, N, env, W, zones, dP = setup
    U = pattern(env, kind)
    assert np.linalg.norm(U, axis=1).max() == pytest.approx(1.0)
    D, amps = operation_variants(U, zones.radii, 7)
    assert amps[0] == -amps[-1] == pytest.approx(-max_amplitude(U, zones.radii))
    assert np.all(np.linalg.norm(D, axis=2) <= zones.radii * (1 + 1e-9))   # inside every ball
    d = deviations(W, N, D)
    assert np.abs(d).max() <= 1.0 + 1e-9                                   # so every one conforms
    # the largest amplitude is tight: a bit more leaves some zone
    bigger = 1.01 * amps[-1] * U
    assert np.any(np.linalg.norm(bigger, axis=1) > zones.radii)


def test_operation_patterns_respect_frozen_points(setup):
    part, X, N, env, W, zones, dP = setup
    frozen = np.zeros(env.g, bool)
    frozen[:6] = True
    U = pattern(env, "bend", frozen=frozen)
    np.testing.assert_array_equal(U[frozen], 0.0)
    with pytest.raises(ValueError, match="unknown operation"):
        pattern(env, "fold")


def test_labels_recover_the_pattern_mix(setup):
    part, X, N, env, W, zones, dP = setup
    pats = {k: pattern(env, k) for k in PATTERNS}
    mixes = np.stack([0.3 * pats["bend"], 0.2 * pats["twist"], 0.1 * pats["bend"] + 0.1 * pats["punch"], dP])
    lab = label_variants(W, N, pats, mixes)
    names = lab["names"]
    assert lab["shares"][0, names.index("bend")] == pytest.approx(1.0, abs=1e-6)
    assert lab["shares"][1, names.index("twist")] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_allclose(lab["coefficients"][2, [names.index("bend"), names.index("punch")]], [0.1, 0.1], atol=1e-9)
    np.testing.assert_allclose(lab["explained"][:3], 1.0, atol=1e-9)
    assert 0 <= lab["explained"][3] < 1                           # a random variant is only partly explained
    np.testing.assert_allclose(lab["shares"].sum(axis=1), np.clip(lab["explained"], 0, 1), atol=1e-9)



def test_labels_summed_over_vertex_blocks_equal_a_plain_least_squares(setup):
    """The labels come from normal equations summed block by block (no V x K fields): the same
    coefficients and R^2 as lstsq on the whole fields, for one block or many."""
    part, X, N, env, W, zones, dP = setup
    pats = {k: pattern(env, k) for k in PATTERNS}
    rng = np.random.default_rng(3)
    D = np.concatenate([dP[None], rng.normal(0, 0.1, (3, env.g, 3)), 0.4 * pats["twist"][None]])
    B = np.stack([np.sum((W @ pats[k]) * N, axis=1) for k in PATTERNS], axis=1)
    F = np.stack([np.sum((W @ d) * N, axis=1) for d in D], axis=1)
    coef, *_ = np.linalg.lstsq(B, F, rcond=None)
    r2 = 1 - np.sum((F - B @ coef) ** 2, axis=0) / np.sum(F**2, axis=0)
    for chunk in (None, 7 * 8 * 4 * (len(PATTERNS) + len(D))):        # one block; blocks of 7 vertices
        lab = label_variants(W, N, pats, D, chunk_bytes=chunk)
        np.testing.assert_allclose(lab["coefficients"], coef.T, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(lab["explained"], r2, atol=1e-10)
    assert lab["explained"][-1] == pytest.approx(1.0, abs=1e-10)


def test_resolution_sweep_finer_envelopes_represent_the_reference_better():
    from core.validation.sweep import default_envelopes, reference_deformation, resolution_sweep
    part = hinge_plate(spacing=3.0)
    X = part.vertices
    N = vertex_normals(X, part.faces)
    envs = [e for e in default_envelopes(5) if e["basis"] == "bezier"] + [default_envelopes(5)[-1]]
    rows = resolution_sweep(X, N, 1.0, envelopes=envs, samples=200)
    assert [r["g"] for r in rows] == [8, 27, 64, 125, 125]
    bez = [r for r in rows if r["basis"] == "bezier"]
    fits = [r["reference_fit_rms_mm"] for r in bez]
    assert fits[-1] < 0.25 * fits[0]                     # more control points, better representation
    assert all(b <= a * 1.05 for a, b in zip(fits, fits[1:]))
    ref = reference_deformation(X)
    assert all(r["reference_fit_rms_mm"] < r["reference_rms_mm"] for r in rows)
    assert all(r["rms_variation_mm"] > 0 and r["radius_min_mm"] > 0 for r in rows)
    assert rows[-1]["uninfluenced"] >= 0 and np.isfinite(ref).all()


def test_the_sweeps_variation_rms_is_the_samples_rms_whatever_the_chunks(monkeypatch):
    """rms_variation_mm, summed a few samples at a time, against every sample's deviations at once."""
    from core.runtime import budget
    from core.validation.sweep import resolution_sweep
    part = hinge_plate(spacing=4.0)
    X = part.vertices
    N = vertex_normals(X, part.faces)
    spec = {"label": "b 3x3x2", "counts": (3, 3, 2), "basis": "bezier"}
    env = Envelope.around(X, counts=(3, 3, 2), padding=0.02)
    W = env.weights(X)
    radii = solve_radii(env, X, N, 1.0, max_radius=10.0, weights=W).radii
    D = Sampler(radii, eta=3.0, truncate=True, seed=0).draw(50)
    d = np.einsum("qvc,vc->vq", np.einsum("vj,qjc->qvc", W, D), N)
    want = np.sqrt(np.mean(d**2))
    monkeypatch.setattr(budget, "CHUNK_BYTES", 8 * len(X) * 7)          # seven samples per chunk
    row, = resolution_sweep(X, N, 1.0, envelopes=[spec], samples=50)
    assert row["rms_variation_mm"] == pytest.approx(want, rel=1e-12)

