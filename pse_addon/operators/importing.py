"""Importing what a study starts from: a CAE shell deck or scan points (File > Import, and by
dropping a file on the viewport), and a preset dropped on the active part."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from .study import PSEOperator, mesh_poll

#: The units a deck or a scan may be written in.
UNIT_ITEMS = [("mm", "Millimetres", ""), ("m", "Metres", ""), ("in", "Inches", "")]


class _DroppedOrBrowsed(ImportHelper):
    """A file import that runs at once when the file was dropped on the viewport (its path is set),
    else opens the file browser."""

    def invoke(self, context, event):
        if self.filepath:
            return self.execute(context)
        return ImportHelper.invoke(self, context, event)


class PSE_OT_import_cae(PSEOperator, _DroppedOrBrowsed, bpy.types.Operator):
    """Import a shell mesh from an Abaqus (.inp) or Nastran (.bdf, .nas) deck"""

    bl_idname = "pse.import_cae"
    bl_label = "Import CAE Shell Mesh"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.inp;*.bdf;*.nas", options={"HIDDEN"})
    unit: EnumProperty(name="Deck unit", default="mm", items=UNIT_ITEMS)

    def run(self, context, progress):
        from ..jobs import cae, importers
        from ..scene import mesh
        deck = cae.read_deck_part(self.filepath)
        vertices, faces, notes = deck.vertices, deck.faces, deck.notes
        scene = context.scene
        mm = importers.UNITS_MM[self.unit]
        obj = mesh.create_part_object(Path(self.filepath).stem, vertices * mm, faces, scene, deck.groups,
                                      collection=context.collection)
        importers.mark_deck(obj, self.filepath, deck.node_ids, mm, deck.element_ids)
        context.view_layer.objects.active = obj
        obj.select_set(True)
        self.note(notes)
        self.report({"INFO"}, f"imported {len(vertices)} nodes, {sum(len(f) for f in faces)} shell elements")
        return {"FINISHED"}


class PSE_OT_import_scan(PSEOperator, _DroppedOrBrowsed, bpy.types.Operator):
    """Import a measured scan (points: .xyz, .csv, .txt, .npy) as a point-cloud mesh, to fit with Fit Measured Part"""

    bl_idname = "pse.import_scan"
    bl_label = "Import Scan Points"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(subtype="FILE_PATH", options={"SKIP_SAVE"})
    filter_glob: StringProperty(default="*.xyz;*.csv;*.txt;*.npy", options={"HIDDEN"})
    unit: EnumProperty(name="Scan unit", default="mm", items=UNIT_ITEMS)

    def run(self, context, progress):
        from ..jobs import importers
        from ..scene import mesh
        pts = importers.read_points(self.filepath, importers.UNITS_MM[self.unit])
        scene = context.scene
        me = mesh.new_mesh(Path(self.filepath).stem, pts / (1000.0 * scene.unit_settings.scale_length),
                                  np.zeros((0, 3), dtype=np.int64))
        obj = bpy.data.objects.new(Path(self.filepath).stem, me)
        context.collection.objects.link(obj)
        self.report({"INFO"}, f"imported {len(pts)} scan points as '{obj.name}': select it, then the part, "
                              "and press Fit Measured Part")
        return {"FINISHED"}


class _DropOnViewport:
    """Files dropped on a 3D viewport."""

    @classmethod
    def poll_drop(cls, context):
        return context.area is not None and context.area.type == "VIEW_3D"


class PSE_FH_cae(_DropOnViewport, bpy.types.FileHandler):
    bl_idname = "PSE_FH_cae"
    bl_label = "CAE shell deck"
    bl_import_operator = "pse.import_cae"
    bl_file_extensions = ".inp;.bdf;.nas"


class PSE_FH_scan(_DropOnViewport, bpy.types.FileHandler):
    bl_idname = "PSE_FH_scan"
    bl_label = "Scan points"
    bl_import_operator = "pse.import_scan"
    bl_file_extensions = ".xyz;.csv;.npy"


class PSE_FH_preset(_DropOnViewport, bpy.types.FileHandler):
    """A preset applies to the active part."""

    bl_idname = "PSE_FH_preset"
    bl_label = "PSE study preset"
    bl_import_operator = "pse.preset_apply"
    bl_file_extensions = ".toml"

    @classmethod
    def poll_drop(cls, context):
        return super().poll_drop(context) and mesh_poll(context)


def menu_import(self, context):
    self.layout.operator(PSE_OT_import_cae.bl_idname, text="CAE Shell Mesh (.inp, .bdf, .nas)")
    self.layout.operator(PSE_OT_import_scan.bl_idname, text="Scan Points (.xyz, .csv, .npy)")


CLASSES = (PSE_OT_import_cae, PSE_OT_import_scan, PSE_FH_cae, PSE_FH_scan, PSE_FH_preset)
