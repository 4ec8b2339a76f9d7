"""Add-on preferences: where CalculiX is (used by the restrained analysis from the panel)."""

from __future__ import annotations

import bpy
from bpy.props import StringProperty


class PSE_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = __package__.rsplit(".", 1)[0]          # the extension's package, e.g. bl_ext.user_default.pse_variation

    ccx_path: StringProperty(name="CalculiX (ccx)", subtype="FILE_PATH", default="",
                             description="The ccx executable for the restrained analysis (empty: the PSE_CCX "
                                         "environment variable, then ccx on the PATH)")

    def draw(self, context):
        self.layout.prop(self, "ccx_path")


CLASSES = (PSE_AddonPreferences,)
