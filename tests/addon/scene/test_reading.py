"""What the study reads of a part, and what it says of what it does not apply."""

import bpy
import numpy as np
from addon_helpers import ext

mesh = ext("pse_addon.scene.mesh")


def test_an_unapplied_object_scale_is_noted_and_the_mesh_data_studied(part):
    read = lambda: mesh.read_part(part, bpy.context.evaluated_depsgraph_get(), bpy.context.scene)  # noqa: E731
    plain = read()
    assert not any("scale" in n for n in plain.notes)
    part.scale = (2.0, 2.0, 1.0)
    scaled = read()
    assert any("the object's scale (2, 2, 1) is not applied" in n for n in scaled.notes), scaled.notes
    np.testing.assert_array_equal(scaled.vertices, plain.vertices)        # its mesh data, as it is
    part.scale = (1.0, 1.0, 1.0)
