"""Add-on preferences: the CalculiX executable, the engine's threads, the display exaggeration of new
studies and the folder exports and saved presets start from — each read where it applies."""

from __future__ import annotations

import bpy
from bpy.props import FloatProperty, IntProperty, StringProperty

#: The extension's package (e.g. ``bl_ext.user_default.pse_variation``): this module is
#: ``<package>.pse_addon.properties.preferences``.
EXTENSION = __package__.rsplit(".", 2)[0]


class PSE_AddonPreferences(bpy.types.AddonPreferences):
    bl_idname = EXTENSION

    ccx_path: StringProperty(name="CalculiX (ccx)", subtype="FILE_PATH", default="",
                             description="The ccx executable for the restrained analysis (empty: the PSE_CCX "
                                         "environment variable, then ccx on the PATH)")
    threads: IntProperty(name="Threads", default=0, min=0, max=512,
                         description="Threads of the engine's linear algebra and of CalculiX (0: all cores)")
    exaggeration: FloatProperty(name="Deformation Scale", default=0.0, min=0.0, soft_max=500.0,
                                description="Display exaggeration of new studies (0: automatic, the largest "
                                            "deviation about 2 % of the part's size)")
    default_folder: StringProperty(name="Default Folder", subtype="DIR_PATH", default="",
                                   description="Where File > Export > PSE Variants starts (empty: the .blend's "
                                               "folder)")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(self, "ccx_path")
        layout.prop(self, "threads")
        layout.prop(self, "exaggeration")
        layout.prop(self, "default_folder")


def get():
    """The add-on's preferences, or None (e.g. not installed as an extension)."""
    addon = bpy.context.preferences.addons.get(EXTENSION)
    return getattr(addon, "preferences", None) if addon is not None else None


CLASSES = (PSE_AddonPreferences,)
