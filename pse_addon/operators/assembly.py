"""Operators of the Assembly panel: add and remove its parts, locators, clamps and joints, and run
the assembly study on the scene's part objects (CalculiX; each part's own settings are its study)."""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty, IntProperty

from ... import core
from .. import names, runner, units
from ..properties import assembly as settings
from ..scene import assembly as scene_assembly
from ..scene import mesh as bridge_mesh

_WHICH = [("PART", "Part", ""), ("LOCATOR", "Locator", ""), ("CLAMP", "Clamp", ""), ("JOINT", "Joint", ""),
          ("MEASURE", "Measure", "")]
_COLLECTIONS = {"PART": ("parts", "part_index"), "LOCATOR": ("locators", "locator_index"),
                "CLAMP": ("clamps", "clamp_index"), "JOINT": ("joints", "joint_index"),
                "MEASURE": ("measures", "measure_index")}


def _cursor_mm(context) -> list:
    return [float(c) * units.mm_per_unit(context.scene) for c in context.scene.cursor.location]


class PSE_OT_assembly_item_add(bpy.types.Operator):
    """Add the active object as a part, or a locator, clamp, joint or measure at the 3D cursor"""

    bl_idname = "pse.assembly_item_add"
    bl_label = "Add"
    bl_options = {"REGISTER", "UNDO"}
    which: EnumProperty(items=_WHICH)

    def execute(self, context):
        a = context.scene.pse_assembly
        names = [p.object.name for p in a.parts if p.object is not None]
        active = context.active_object
        if self.which == "PART":
            if active is None or active.type != "MESH":
                self.report({"ERROR"}, "make the part's mesh object active to add it")
                return {"CANCELLED"}
            if active.name in names:
                self.report({"ERROR"}, f"'{active.name}' is already a part of the assembly")
                return {"CANCELLED"}
            a.parts.add().object = active
            a.part_index = len(a.parts) - 1
            return {"FINISHED"}
        if not names:
            self.report({"ERROR"}, "add the assembly's parts first")
            return {"CANCELLED"}
        attr, index = _COLLECTIONS[self.which]
        on = active.name if active is not None and active.name in names else names[0]
        if self.which == "MEASURE":             # an entry of the assembly's [[measures]], its row a view
            settings.add_measure(context.scene, _cursor_mm(context), on)
            a.measure_index = len(a.measures) - 1
            return {"FINISHED"}
        row = getattr(a, attr).add()
        row.name = f"{self.which[0]}{len(getattr(a, attr))}"
        row.point = _cursor_mm(context)
        if self.which == "JOINT":
            row.part_a, row.part_b = names[0], names[1 % len(names)]
        else:
            row.part = on
        setattr(a, index, len(getattr(a, attr)) - 1)
        return {"FINISHED"}


class PSE_OT_assembly_item_remove(bpy.types.Operator):
    """Remove the selected row"""

    bl_idname = "pse.assembly_item_remove"
    bl_label = "Remove"
    bl_options = {"REGISTER", "UNDO"}
    which: EnumProperty(items=_WHICH)
    index: IntProperty(default=-1)

    def execute(self, context):
        a = context.scene.pse_assembly
        attr, index = _COLLECTIONS[self.which]
        coll = getattr(a, attr)
        if not 0 <= self.index < len(coll):
            return {"CANCELLED"}
        if self.which == "MEASURE":
            settings.remove_measure(context.scene, self.index)
        else:
            coll.remove(self.index)
        setattr(a, index, max(0, min(self.index, len(coll) - 1)))
        return {"FINISHED"}


class PSE_OT_assembly_run(bpy.types.Operator):
    """Run the assembly study: each part zoned with its own settings, located, clamped, joined and
    released (CalculiX), and the assembled variants of every part on the timeline"""

    bl_idname = "pse.assembly_run"
    bl_label = "Run Assembly"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        try:
            cfg = core.assembly.config.from_dict(settings.to_preset(scene))
            objects = {p.object.name: p.object for p in scene.pse_assembly.parts}
            result = core.assembly.run_assembly(cfg, loader=_object_loader(context, objects),
                                                ccx=runner.preferences_ccx(), failed=runner.failed_runs_folder)
            scene_assembly.write_assembly(scene, result, objects)
        except ValueError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        summary = result.summary()
        settings.store_summary(scene, summary)
        scene.pse_assembly.show_free = False
        y = summary["assembly"]["yield"]
        self.report({"INFO"}, f"assembly yield {100 * y['value']:.2f}% (95% CI {100 * y['ci95'][0]:.2f}-"
                              f"{100 * y['ci95'][1]:.2f}%); contact is not modelled")
        return {"FINISHED"}


def _object_loader(context, objects):
    """``loader(spec)``: a part's arrays (mm) read from its object (its modifiers applied)."""
    def load(spec):
        obj = objects[spec.name]
        geo = bridge_mesh.read_part(obj, context.evaluated_depsgraph_get(), context.scene)
        from ..jobs import cae
        deck = obj.get(names.SOURCE_DECK)
        return np.asarray(geo.vertices), geo.faces, geo.groups, cae.deck_material(deck) if deck else None
    return load


CLASSES = (PSE_OT_assembly_item_add, PSE_OT_assembly_item_remove, PSE_OT_assembly_run)
