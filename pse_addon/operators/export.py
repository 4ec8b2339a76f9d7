"""File > Export > PSE Variants (``pse.export_variants``): the active part's nominal and variants
as CAE decks (a part imported from a deck: the deck with new node coordinates), meshes or csv."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty, EnumProperty, StringProperty

from ..active import active_part
from ..jobs import export
from ..properties import preferences
from .study import PSEOperator

FORMAT_ITEMS = [("stl", "STL", "Binary STL, the study's triangles"),
                ("ply", "PLY", "Binary PLY, double precision, vertex order kept"),
                ("obj", "OBJ", "ASCII OBJ, vertex order kept"),
                ("csv", "CSV", "vertex, x, y, z, dx, dy, dz, d per variant"),
                ("inp", "Abaqus deck", "The part's own .inp with new node coordinates (a part imported from a deck)"),
                ("bdf", "Nastran deck", "The part's own .bdf with new node coordinates (a part imported from a deck)")]


class PSE_OT_export_variants(PSEOperator, bpy.types.Operator):
    """Write the nominal and the variants of the active part, one file each, into a new folder
    <part>_<format> inside the folder you choose"""

    bl_idname = "pse.export_variants"
    bl_label = "Export PSE Variants"
    bl_options = {"REGISTER"}

    directory: StringProperty(subtype="DIR_PATH", options={"SKIP_SAVE"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN"})
    format: EnumProperty(name="Format", items=FORMAT_ITEMS, default="stl")
    variants: StringProperty(name="Variants", default="",
                             description="Which variants, e.g. 1-10,25 (empty: all)")
    overwrite: BoolProperty(name="Replace an earlier export", default=False,
                            description="Replace the <part>_<format> folder of an earlier export")

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and part.pse.has_variants

    def invoke(self, context, event):
        if self.directory:
            return self.execute(context)
        self.directory = default_directory()
        context.window_manager.fileselect_add(self)
        return {"RUNNING_MODAL"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "format")
        layout.prop(self, "variants")
        layout.prop(self, "overwrite")

    def run(self, context, progress):
        part = active_part(context)
        if not self.directory:
            raise ValueError("choose a folder to export into")
        out, files = export.export_part(context, part, self.directory, self.format, self.variants,
                                              self.overwrite,
                                              progress=lambda done, total: progress("export", done / total))
        self.report({"INFO"}, f"exported {len(files)} files ({files[0]}, ...) to {out}")
        return {"FINISHED"}


def default_directory() -> str:
    """Where the export's file browser starts: the preferences' folder, else the .blend's folder."""
    import os
    folder = getattr(preferences.get(), "default_folder", "")
    if folder:
        return bpy.path.abspath(folder)
    return os.path.dirname(bpy.data.filepath) if bpy.data.filepath else ""


def menu_export(self, context):
    self.layout.operator(PSE_OT_export_variants.bl_idname, text="PSE Variants (.inp, .bdf, .stl, .ply, .obj, .csv)")


CLASSES = (PSE_OT_export_variants,)
