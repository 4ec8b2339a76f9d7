"""The compiled mesh kernels (core/native/mesh.c) against the numpy / scipy path and a plain
walk over the faces: the same counts on triangles, quads and mixed polygons, with flipped faces,
boundaries, non-manifold edges, several components, repeated corners and a vertex of high degree."""

import numpy as np
import pytest

from core import hinge_plate, native
from core.geometry import mesh

pytestmark = pytest.mark.skipif(native.orient_kernel() is None, reason="no compiled kernels for this machine")


def both(faces, n_vertices, monkeypatch):
    """(compiled, numpy) orientation reports of the same faces."""
    monkeypatch.delenv("PSE_NATIVE", raising=False)
    a = mesh.orientation_report(faces, n_vertices)
    monkeypatch.setenv("PSE_NATIVE", "0")
    b = mesh.orientation_report(faces, n_vertices)
    monkeypatch.delenv("PSE_NATIVE")
    return a, b


def grid(n, quads):
    idx = np.arange(n * n).reshape(n, n)
    q = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    return q if quads else np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])


@pytest.mark.parametrize("kind", ["triangles", "quads", "mixed polygons", "padded"])
@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_check_counts_as_the_numpy_path(kind, seed, monkeypatch):
    rng = np.random.default_rng(seed)
    n = 12
    f = grid(n, kind != "triangles")
    f = np.vstack([f, f[:, ::-1] + n * n, f + 2 * n * n])          # three components, one wound the other way
    faces = [list(x) for x in f]
    if kind in ("mixed polygons", "padded"):                         # split some quads into triangles
        faces = [p for q in faces for p in ([q[:3], [q[0], q[2], q[3]]] if rng.random() < 0.4 else [q])]
    for i in rng.choice(len(faces), size=len(faces) // 6, replace=False):
        faces[i] = faces[i][::-1]
    V = 3 * n * n + 1
    faces.append([0, 1, V - 1])                                     # a third face on edge 0-1 (non-manifold) ...
    faces.append([5, 5, 6])                                         # ... and a face with a repeated corner
    if kind == "padded":                                            # the results bundle's -1 padding
        width = max(len(x) for x in faces)
        arg = np.array([x + [-1] * (width - len(x)) for x in faces])
    elif kind == "mixed polygons":
        arg = faces
    else:
        arg = np.array([x[:3] for x in faces] if kind == "triangles" else
                       [x if len(x) == 4 else x + [x[-1]] for x in faces])
    a, b = both(arg, V, monkeypatch)
    assert a == b
    assert a.inconsistent_edges > 0 and a.flipped_faces > 0 and a.boundary_edges > 0 and a.non_manifold_edges >= 1
    assert a.orientable


def test_a_vertex_shared_by_many_faces_and_a_moebius_strip(monkeypatch):
    m = 200                                                          # a fan: 200 edges at vertex 0 (heapsort path)
    fan = np.array([[0, 1 + i, 1 + (i + 1) % m] for i in range(m)])
    fan[::3] = fan[::3, ::-1]
    a, b = both(fan, m + 1, monkeypatch)
    assert a == b and a.flipped_faces == len(fan[::3])
    n = 12
    strip = np.array([[2 * i, 2 * i + 1, 2 * i + 3, 2 * i + 2] for i in range(n - 1)] + [[2 * n - 2, 2 * n - 1, 0, 1]])
    a, b = both(strip, 2 * n, monkeypatch)
    assert a.orientable is b.orientable is False
    assert (a.inconsistent_edges, a.boundary_edges, a.non_manifold_edges) == \
        (b.inconsistent_edges, b.boundary_edges, b.non_manifold_edges)


def test_the_demo_part_and_bad_indices(monkeypatch):
    part = hinge_plate(spacing=3.0)
    a, b = both(part.faces, len(part.vertices), monkeypatch)
    assert a == b and a.consistent and a.boundary_edges > 0
    with pytest.raises(ValueError, match="face indices must lie in"):
        mesh.orientation_report(np.array([[0, 1, 9]]), 3)


@pytest.mark.parametrize("kind", ["triangles", "quads", "mixed polygons"])
def test_area_sums_are_numpys_bits(kind, monkeypatch):
    part = hinge_plate(spacing=4.0)
    v, f = part.vertices, part.faces
    rng = np.random.default_rng(1)
    v = v + rng.normal(scale=0.3, size=v.shape)                     # not planar: every rounding shows
    if kind != "triangles":                                         # pairs of triangles as quads
        f = np.column_stack([f[0::2], f[1::2, 2]])[: len(f) // 2]
    if kind == "mixed polygons":
        f = [list(x) for x in f[:300]] + [list(x[:3]) for x in f[300:]] + [[0, 1, 2, 3, 4]]
    v = np.vstack([v, [[1e3, 1e3, 1e3]]])                           # a vertex no face uses
    f = [list(x) for x in f] + [[0, 0, 1]]                          # and a degenerate face
    results = []
    for setting in ("1", "0"):
        monkeypatch.setenv("PSE_NATIVE", setting)
        r = mesh.check_mesh(v, f)
        results.append((mesh.face_areas(v, f), mesh.vertex_normals(v, f), r.normals, r.degenerate_faces,
                        r.zero_normal_vertices, r.unreferenced_vertices))
    for a, b in zip(*results):
        assert np.array_equal(a, b)
    assert np.array_equal(results[0][1], results[0][2])
    assert results[0][3] >= 1 and len(v) - 1 in results[0][5]
