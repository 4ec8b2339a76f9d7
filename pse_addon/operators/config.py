"""Operators that edit the active part's stored configuration from the panel: tolerance regions,
locators, measures and fixture points (add / remove), and resetting a preset key without a widget."""

from __future__ import annotations

import bpy

from .. import names
from ..active import active_part
from ..properties import config_store
from ..units import mm_per_unit


class _ConfigEdit:
    """An operator that edits the active part's stored configuration: ``edit(context, part, data)``
    changes the nested dict (returning False when there is nothing to do), which is then stored."""

    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        part = active_part(context)
        if part is None:
            self.report({"ERROR"}, "select the part first")
            return {"CANCELLED"}
        data = config_store.raw(part)
        if self.edit(context, part, data) is False:
            return {"CANCELLED"}
        config_store.write(part, data)
        return {"FINISHED"}


_LISTS = [("LOCATOR", "Locator", ""), ("MEASURE", "Measure", ""), ("FIXTURE", "Fixture point", "")]
_LIST_KEYS = {"LOCATOR": "locators", "MEASURE": "measures", "FIXTURE": "fixture_points"}
_INDEX = {"LOCATOR": "locator_index", "MEASURE": "measure_index", "FIXTURE": "fixture_index"}


def _list(data, which):
    return config_store.list_of(data, _LIST_KEYS[which])


class PSE_OT_region_add(_ConfigEdit, bpy.types.Operator):
    """Add a tolerance region from a vertex group"""

    bl_idname = "pse.region_add"
    bl_label = "Add Region"

    def edit(self, context, part, data):
        groups = [g.name for g in part.vertex_groups if not g.name.startswith(names.PREFIX)]
        entries = config_store.region_entries(data)
        half = min(part.pse.upper, -part.pse.lower) if part.pse.tolerance_kind == "LOWER_UPPER" else \
            0.5 * part.pse.profile if part.pse.tolerance_kind == "PROFILE" else part.pse.limit
        regions = [e for e in entries if e["kind"] != "EXCLUDE"]
        excluded = [e for e in entries if e["kind"] == "EXCLUDE"]
        regions.append({"group": groups[0] if groups else "", "limit": config_store.float_from_widget(half),
                        "kind": "LIMIT"})
        config_store.set_region_entries(data, regions + excluded)
        part.pse.region_index = len(regions) - 1          # the new region is the active row


class PSE_OT_region_remove(_ConfigEdit, bpy.types.Operator):
    """Remove this tolerance region"""

    bl_idname = "pse.region_remove"
    bl_label = "Remove Region"

    index: bpy.props.IntProperty()

    def edit(self, context, part, data):
        entries = config_store.region_entries(data)
        if not 0 <= self.index < len(entries):
            return False
        del entries[self.index]
        config_store.set_region_entries(data, entries)


class PSE_OT_list_item_add(_ConfigEdit, bpy.types.Operator):
    """Add a locator, a measure or a fixture point at the centre of the part"""

    bl_idname = "pse.list_item_add"
    bl_label = "Add"

    which: bpy.props.EnumProperty(items=_LISTS)

    def edit(self, context, part, data):
        mm = mm_per_unit(context.scene)
        centre = [round(sum(c[a] for c in part.bound_box) / 8 * mm, 3) for a in range(3)]
        items = _list(data, self.which)
        if self.which == "LOCATOR":
            items.append({"name": f"L{len(items) + 1}", "point": centre, "direction": "z"})
        elif self.which == "FIXTURE":
            items.append({"name": f"F{len(items) + 1}", "point": centre, "direction": "z", "kind": "locator"})
        else:
            items.append({"name": f"M{len(items) + 1}", "point": centre, "direction": "normal",
                          "lsl": -0.5, "usl": 0.5})
        setattr(part.pse, _INDEX[self.which], len(items) - 1)       # the new item is the active row


class PSE_OT_list_item_remove(_ConfigEdit, bpy.types.Operator):
    """Remove this locator, measure or fixture point"""

    bl_idname = "pse.list_item_remove"
    bl_label = "Remove"

    which: bpy.props.EnumProperty(items=_LISTS)
    index: bpy.props.IntProperty()

    def edit(self, context, part, data):
        items = _list(data, self.which)
        if not 0 <= self.index < len(items):
            return False
        del items[self.index]


class PSE_OT_config_key_reset(bpy.types.Operator):
    """Remove this setting from the study (its default applies)"""

    bl_idname = "pse.config_key_reset"
    bl_label = "Reset Setting"
    bl_options = {"REGISTER", "UNDO"}

    section: bpy.props.StringProperty()
    key: bpy.props.StringProperty()

    def execute(self, context):
        part = active_part(context)
        if part is None or (self.section, self.key) not in config_store.NO_WIDGET:
            self.report({"ERROR"}, f"not a setting that can be reset here: {self.section}.{self.key}")
            return {"CANCELLED"}
        default = getattr(getattr(config_store.core.StudyConfig(), self.section), self.key)
        config_store.put(part, self.section, self.key, default)
        return {"FINISHED"}


CLASSES = (PSE_OT_region_add, PSE_OT_region_remove, PSE_OT_config_key_reset, PSE_OT_list_item_add,
           PSE_OT_list_item_remove)
