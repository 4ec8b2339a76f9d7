"""The command line's lighter apply: the study's W is dropped before the shape keys
are written, the keys come from a float32 copy through one reused offsets buffer, and they are the
same variants as the float64 path's, chunk boundaries included."""

import bpy
import numpy as np
import pytest
from addon_helpers import ext

core = ext("core")
runner = ext("pse_addon.runner")
config_store = ext("pse_addon.properties.config_store")


def _keys(part, K):
    blocks = part.data.shape_keys.key_blocks
    co = np.empty(len(part.data.vertices) * 3, dtype=np.float32)
    out = []
    for q in range(1, K + 1):
        blocks[f"PSE_{q:04d}"].data.foreach_get("co", co)
        out.append(co.reshape(-1, 3).copy())
    return np.array(out)


def _study(part, release):
    inputs = runner.study_inputs(bpy.context, part, config_store.config_of(part))
    result = runner.compute_study(inputs)
    result, _ = runner.apply_study(bpy.context, part, inputs, result, release_weights=release)
    return result


@pytest.mark.parametrize("chunk_variants", [2, 100])
def test_released_weights_give_the_same_keys(part, monkeypatch, chunk_variants):
    part.pse.samples, part.pse.variants = 300, 5
    n = len(part.data.vertices)
    # Two variants' offsets a chunk: chunks 1-2, 3-4 and a short last one (5) share the buffer.
    monkeypatch.setattr(core.runtime.budget, "CHUNK_BYTES", 8 * n * 3 * chunk_variants)
    kept = _study(part, release=False)
    assert kept.weights is not None
    before = _keys(part, 5)
    released = _study(part, release=True)
    assert released.weights is None                          # dropped: the command line needs it no further
    after = _keys(part, 5)
    np.testing.assert_array_equal(released.displacements, kept.displacements)
    # The same variants, to the float32 coordinate's own resolution (200 mm: 1.5e-5 mm)
    np.testing.assert_allclose(after, before, rtol=0, atol=3e-5)
    V = released.vertices
    W = released.envelope.weights(V, outside="clamp")
    true = np.array([released.envelope.deform(V, d, weights=W) for d in released.displacements])
    np.testing.assert_allclose(after, true, rtol=0, atol=5e-5)
    released.bundle()                                        # the bundle needs no W
