"""The restrained (compliant) state with CalculiX itself: no stand-in solver."""

import os
from pathlib import Path

import numpy as np
import pytest

from core import StudyConfig, hinge_plate, run_study, vertex_normals
from core.reference import calculix as cx

ROOT = Path(__file__).resolve().parents[3]
PRESET = ROOT / "presets" / "hinge_plate_restrained.toml"


@pytest.fixture(scope="module")
def ccx():
    try:
        return cx.find_ccx()
    except cx.CalculixError as exc:
        if os.environ.get("CI"):
            pytest.fail(str(exc))                    # make test installs it; CI must not skip these
        pytest.skip(str(exc))


def strip(nx=40, ny=4, length=100.0, width=10.0):
    xs, ys = np.linspace(0, length, nx + 1), np.linspace(0, width, ny + 1)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(X.size).reshape(X.shape)
    F = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    return V, F


def test_a_clamped_strip_with_a_prescribed_tip_displacement_matches_the_beam(ccx):
    V, F = strip(nx=80)
    N = vertex_normals(V, F)
    # A clamp of point DOFs: the first two rows of nodes held in x, y, z (a shell edge alone could still turn
    # about it), so the beam starts at the second row, x_c = 1.25 mm.
    xc = 1.25
    clamp = [{"point": V[i].tolist(), "direction": d} for i in np.flatnonzero(V[:, 0] <= xc + 1e-9) for d in "xyz"]
    tip = [{"point": V[i].tolist(), "direction": "z"} for i in np.flatnonzero(V[:, 0] == 100.0)]
    fixture = cx.resolve_fixture(clamp + tip, V, N, {})
    S, info = cx.influence_coefficients(V, F, cx.Material(1.0, 210000.0, 0.3), fixture, ccx=ccx)
    assert info["load_cases"] == len(fixture) == 35
    w = S[len(clamp):].sum(axis=0)[:, 2]                 # every tip node moved 1 mm along z, the clamp held
    mid = np.isclose(V[:, 1], 5.0)
    for target in (0.25, 0.5, 0.75):
        at = np.flatnonzero(mid & np.isclose(V[:, 0], xc + target * (100 - xc), atol=0.625))[0]
        xi = (V[at, 0] - xc) / (100 - xc)
        beam = (3 * xi**2 - xi**3) / 2                   # tip-loaded cantilever, unit tip deflection
        assert w[at] == pytest.approx(beam, rel=0.03), xi


@pytest.fixture(scope="module")
def restrained(ccx):
    part = hinge_plate(spacing=4.0)
    cfg = StudyConfig.from_toml(PRESET, samples=1000, variants=5)
    return part, run_study(cfg, part.vertices, part.faces, part.groups, compliant={"ccx": ccx})


def test_the_fixture_dofs_of_every_restrained_variant_are_at_nominal(restrained):
    part, res = restrained
    ref = res.reference
    U = ref.restrained_displacements(res.weights, res.displacements)
    for f in ref.fixture:
        assert np.abs(U[:, f["vertex"]] @ f["direction"]).max() < 1e-6
    # the normal deviations kept in the bundle are those of the restrained shapes
    d = np.einsum("kvc,vc->kv", U, res.normals)
    np.testing.assert_allclose(res.bundle().arrays["variant_restrained"], d, atol=1e-12)


def test_a_restrained_variant_equals_a_direct_calculix_run_of_its_fixture_moves(restrained, ccx):
    part, res = restrained
    ref = res.reference
    dP = res.displacements[2]
    u = np.asarray(res.weights) @ dP                                  # the free-state variant
    moves = np.array([f["direction"] @ u[f["vertex"]] for f in ref.fixture])
    direct = u + cx.direct_response(res.vertices, res.faces, ref.material, ref.fixture, -moves, ccx=ccx)
    ours = ref.restrained_displacements(res.weights, dP[None])[0]
    assert np.abs(ours - direct).max() <= 1e-4 * np.abs(direct).max()


def test_free_and_restrained_results_side_by_side(restrained):
    part, res = restrained
    s = res.summary()
    assert s["reference"]["mode"] == "restrained" and len(s["reference"]["fixture"]) == 12
    assert {f["kind"] for f in s["reference"]["fixture"]} == {"locator", "clamp"}
    free, held = s["free_state"], s["restrained_state"]
    assert held["yield"] == s["yield"]["value"] and free["rho_max"] > held["rho_max"]
    arrays = res.bundle().arrays
    assert arrays["fixture_sensitivity"].shape == (12, len(res.vertices), 3)
    assert arrays["fixture_points"].shape == (12, 3) and arrays["fixture_vertices"].shape == (12,)
    assert arrays["free_rho"].shape == (1000,) and s["material"] == {"thickness": 1.2, "E": 210000.0, "nu": 0.3}


def test_a_fixture_that_leaves_a_rigid_motion_free_is_refused(ccx):
    part = hinge_plate(spacing=6.0)
    N = vertex_normals(part.vertices, part.faces)
    import tomllib
    points = tomllib.loads(PRESET.read_text())["fixture"]["points"]
    no_x = [p for p in points if p["direction"] != "x"]
    with pytest.raises(ValueError, match=r"leaves a rigid motion free: translation along \[1, 0, 0\]"):
        cx.resolve_fixture(no_x, part.vertices, N, part.groups)
    with pytest.raises(ValueError, match="is not along x, y or z"):
        cx.resolve_fixture(points[:5] + [{"point": [0.0, 40.0, 0.0], "direction": [1.0, 1.0, 0.0]}],
                           part.vertices, N, part.groups)
    with pytest.raises(ValueError, match="needs \\[fixture\\] points"):
        StudyConfig.from_dict({"reference": {"mode": "restrained"}, "fixture": {"points": points[:4]}})


def test_missing_or_failing_calculix_is_a_clear_error(monkeypatch, tmp_path):
    V, F = strip(nx=4, ny=2)
    N = vertex_normals(V, F)
    fixture = cx.resolve_fixture([{"point": V[i].tolist(), "direction": d} for i in (0, 1, 3) for d in "xyz"],
                                 V, N, {})
    monkeypatch.setenv("PSE_CCX", str(tmp_path / "no_ccx_here"))
    with pytest.raises(cx.CalculixError, match="apt-get install calculix-ccx.*--ccx PATH.*PSE_CCX"):
        cx.influence_coefficients(V, F, cx.Material(), fixture)
    monkeypatch.delenv("PSE_CCX")
    fake = tmp_path / "ccx"
    fake.write_text("#!/bin/sh\necho ' *ERROR reading *MATERIAL: no elastic constants'\nexit 1\n")
    fake.chmod(0o755)
    with pytest.raises(cx.CalculixError, match=r"CalculiX failed \(exit code 1\): \*ERROR reading \*MATERIAL"):
        cx.influence_coefficients(V, F, cx.Material(), fixture, ccx=str(fake))


def test_a_piece_of_the_part_the_fixture_does_not_hold_is_a_singular_model():
    V1, F1 = strip(nx=8, ny=2)
    V = np.vstack([V1, V1 + [0.0, 0.0, 30.0]])            # a second, separate strip
    F = np.vstack([F1, F1 + len(V1)])
    N = vertex_normals(V, F)
    points = [{"point": V1[i].tolist(), "direction": d} for i in (0, 2, 6) for d in "xyz"]
    cx.resolve_fixture(points, V, N, {})                   # the whole part looks held ...
    with pytest.raises(cx.CalculixError, match=r"the model is singular: the part has 2 separate pieces and piece 2 "
                                               r"\(27 vertices, around \[50.0, 5.0, 30.0\] mm\) is not held"):
        cx.resolve_fixture(points, V, N, {}, F)            # ... but its second piece is not
    held = points + [{"point": V[len(V1) + i].tolist(), "direction": d} for i in (0, 2, 6) for d in "xyz"]
    assert len(cx.resolve_fixture(held, V, N, {}, F)) == 18
