"""An assembly whose plate holds a row of sliver quads (0.03 mm in a 1 mm sheet): the slivers are
collapsed in both CalculiX models, and the assembled map equals that of the plate meshed without them."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_assembly import bracket_on_plate_spec, part  # noqa: E402  (the bracket welded on a plate)

from core.assembly.influence import assembled_map  # noqa: E402
from core.assembly.process import resolve_process  # noqa: E402


def plate(slivers: bool):
    xs = np.arange(-5.0, 85.0 + 1e-9, 5.0)
    if slivers:
        xs = np.sort(np.r_[xs, 40.03])                  # a column of quads 0.03 mm wide
    ys = np.arange(-5.0, 65.0 + 1e-9, 5.0)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    idx = np.arange(X.size).reshape(X.shape)
    F = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    return np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, -1.0)]), F


def test_sliver_quads_in_an_assembly_are_collapsed_and_the_map_equals_the_plate_without_them(ccx):
    maps = {}
    for slivers in (True, False):
        parts, spec = bracket_on_plate_spec(210000.0)
        parts["plate"] = part(*plate(slivers))
        maps[slivers] = (parts, assembled_map(parts, resolve_process(spec, parts), ccx=ccx))
    (parts, with_), (plain_parts, without) = maps[True], maps[False]
    assert list(with_.info["slivers"]) == ["plate"] and len(with_.info["slivers"]["plate"]) == 14
    assert "slivers" not in without.info
    nb = len(parts["bracket"].vertices)
    Xs, X0 = parts["plate"].vertices, plain_parts["plate"].vertices
    same = np.array([np.flatnonzero(np.all(np.isclose(Xs, x), axis=1))[0] for x in X0])   # the common nodes
    order = np.r_[np.arange(nb), nb + same]
    scale = np.abs(without.T).max()
    assert with_.T.shape[1] == nb + len(Xs) and scale > 0.1
    assert np.abs(with_.T[:, order] - without.T).max() < 1e-3 * scale
