"""The command line's save: a copy of the file written without evaluating the
scene, so Blender does not hold a second copy of every shape key while it writes, and the same file
as the operator's save: shape keys, window manager and screens, and the open file's path kept."""

import bpy
import numpy as np
import pytest
from addon_helpers import ext, make_part

saving = ext("pse_addon.scene.saving")


@pytest.fixture
def keyed_part(scene, demo_geometry):
    part = make_part(scene, demo_geometry, name="keyed")
    part.shape_key_add(name="Basis")
    co = demo_geometry.vertices.astype(np.float32)
    for k in range(3):
        part.shape_key_add(name=f"K{k}", from_mix=False).data.foreach_set("co", (co + k + 1.0).ravel())
    return part


def _updates_during(fn):
    seen = []
    handler = lambda *a: seen.append(a)  # noqa: E731
    bpy.app.handlers.depsgraph_update_post.append(handler)
    try:
        fn()
    finally:
        bpy.app.handlers.depsgraph_update_post.remove(handler)
    return len(seen)


def test_the_copy_is_written_without_evaluating_and_holds_the_keys(keyed_part, demo_geometry, tmp_path):
    opened = bpy.data.filepath
    # the operator through bpy.ops updates the view layer: the part and its keys are evaluated
    keyed_part.data.shape_keys.key_blocks["K0"].value = 0.5
    assert _updates_during(lambda: bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "op.blend"),
                                                               copy=True)) > 0
    keyed_part.data.shape_keys.key_blocks["K0"].value = 0.25
    assert _updates_during(lambda: saving.save_copy_unevaluated(tmp_path / "copy.blend")) == 0
    assert bpy.data.filepath == opened                                # a copy: the open file keeps its path
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "copy.blend"))
    part = bpy.data.objects["keyed"]
    blocks = part.data.shape_keys.key_blocks
    assert [k.name for k in blocks] == ["Basis", "K0", "K1", "K2"]
    assert blocks["K0"].value == pytest.approx(0.25)                 # the last edit, not an evaluated state
    co = np.empty(len(demo_geometry.vertices) * 3, dtype=np.float32)
    blocks["K2"].data.foreach_get("co", co)
    np.testing.assert_allclose(co.reshape(-1, 3), demo_geometry.vertices + 3.0, atol=1e-4)
    assert len(bpy.data.window_managers) == 1 and len(bpy.data.screens) > 0


def test_a_save_that_cannot_be_written_raises(keyed_part, tmp_path):
    with pytest.raises(RuntimeError, match="missing"):
        saving.save_copy_unevaluated(tmp_path / "missing" / "copy.blend")
    assert not (tmp_path / "missing").exists()
