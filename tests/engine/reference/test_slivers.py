"""Sliver shells across a fold: 0.032 mm wide quads in a 1.95 mm sheet, between neighbours that
meet at 30-35 degrees, which CalculiX's shell expansion turns inside out. They are collapsed in the
FE model, the study runs, and its fields equal those of the same sheet meshed without the slivers."""

import numpy as np

from core.geometry.mesh import check_mesh
from core.reference import calculix as cx
from core.reference.slivers import collapse


def folded(fold_deg=35.0, width=0.032):
    """Two 20 mm panels meeting at ``fold_deg``, joined by a row of quads ``width`` mm wide that
    turns half of the fold (None: no sliver row, the panels meet at one line of nodes)."""
    ang = np.radians(fold_deg)
    ys = np.arange(0, 7.3 * 6 + 1e-9, 7.3)
    rows = [[x, 0.0] for x in np.linspace(-20, 0, 6)]
    if width:
        rows.append([width * np.cos(ang / 2), width * np.sin(ang / 2)])
    x0, z0 = rows[-1]
    rows += [[x0 + s * np.cos(ang), z0 + s * np.sin(ang)] for s in np.linspace(0, 20, 6)[1:]]
    V = np.array([[x, y, z] for x, z in rows for y in ys])
    idx = np.arange(len(V)).reshape(len(rows), len(ys))
    F = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4)
    return V, F, idx


def fixture(V, F, idx):
    specs = [{"point": V[i].tolist(), "direction": d} for i in idx[:2].ravel() for d in "xyz"]
    specs += [{"point": V[idx[-1, -1]].tolist(), "direction": "normal"}]
    return cx.resolve_fixture(specs, V, check_mesh(V, F).normals, {})


def test_slivers_across_a_fold_are_collapsed_and_the_fields_equal_the_sheet_without_them(ccx):
    V, F, idx = folded()
    fx = fixture(V, F, idx)
    S, info = cx.influence_coefficients(V, F, cx.Material(1.95), fx, ccx=ccx)
    assert list(info["slivers"]) == list(range(30, 36))          # the sixth row of quads, by its faces
    sliver_row = idx[6]
    np.testing.assert_array_equal(S[:, sliver_row], S[:, idx[5]])    # the collapsed nodes take their partners'
    V0, F0, idx0 = folded(width=0.0)
    S0, info0 = cx.influence_coefficients(V0, F0, cx.Material(1.95), fixture(V0, F0, idx0), ccx=ccx)
    assert "slivers" not in info0
    keep = np.r_[idx[:6].ravel(), idx[7:].ravel()]                 # the same nodes, the sliver row aside
    scale = np.abs(S0).max()
    assert scale > 0.5 and np.abs(S[:, keep] - S0).max() < 1e-3 * scale


def test_a_part_without_short_edges_is_left_as_it_is():
    V, F, _ = folded(width=0.0)
    assert collapse(V, F, cx.Material(1.95)) is None
    m = collapse(*folded()[:2], cx.Material(1.95))
    assert len(m.kept) == len(V) and m.faces.shape == (len(F), 4) and (m.faces[:, 3] >= 0).all()
