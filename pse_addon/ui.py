"""The sidebar tab "PSE" in the 3D viewport: panels in the order of the workflow."""

from __future__ import annotations

import bpy

from . import config_store, names, presets
from .units import mm_per_unit


def _part(context):
    obj = context.active_object
    if obj is not None and obj.type == "LATTICE" and obj.parent is not None:
        return obj.parent
    return obj if obj is not None and obj.type == "MESH" else None


class PSE_MT_presets(bpy.types.Menu):
    bl_idname = "PSE_MT_presets"
    bl_label = "Presets"

    def draw(self, context):
        # Blender's preset menu machinery, over TOML files (the same presets as the command line).
        self.path_menu(presets.search_paths(), "pse.preset_apply",
                       filter_ext=lambda ext: ext.lower() == ".toml")
        layout = self.layout
        layout.separator()
        layout.operator("pse.preset_save", text="Save Current Settings...", icon="ADD")


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "PSE"

    @classmethod
    def poll(cls, context):
        return _part(context) is not None


class PSE_PT_part(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_part"
    bl_label = "Part & Tolerance"

    @classmethod
    def poll(cls, context):
        return True

    def draw_header_preset(self, context):
        self.layout.menu("PSE_MT_presets", text="Presets", icon="PRESET")

    def draw(self, context):
        layout = self.layout
        part = _part(context)
        if part is None:
            layout.label(text="Select the part (a mesh object)", icon="INFO")
            return
        s = part.pse
        layout.label(text=f"{part.name}: {len(part.data.vertices)} vertices", icon="MESH_DATA")
        mm = context.scene.unit_settings.scale_length * 1000.0
        layout.label(text=f"1 unit = {mm:g} mm (scene unit scale)")
        layout.prop(s, "tolerance_kind")
        if s.tolerance_kind == "LIMIT":
            layout.prop(s, "limit")
        elif s.tolerance_kind == "PROFILE":
            layout.prop(s, "profile")
        else:
            row = layout.row(align=True)
            row.prop(s, "lower")
            row.prop(s, "upper")
        box = layout.box()
        box.label(text="Regions (vertex groups)")
        for i, r in enumerate(s.regions):
            row = box.row(align=True)
            row.prop_search(r, "group", part, "vertex_groups", text="")
            row.prop(r, "kind", text="")
            sub = row.row(align=True)
            if r.kind == "LIMIT":
                sub.prop(r, "limit", text="mm")
            elif r.kind == "PROFILE":
                sub.prop(r, "profile", text="zone")
            elif r.kind == "LOWER_UPPER":
                sub.prop(r, "lower", text="")
                sub.prop(r, "upper", text="")
            op = row.operator("pse.region_remove", text="", icon="X")
            op.index = i
        box.operator("pse.region_add", text="Add Region", icon="ADD")
        _draw_no_widget(layout, part)


def _draw_no_widget(layout, part):
    """The preset's keys the panel has no widget for: kept, saved unchanged, resettable."""
    rows = config_store.describe_no_widget(config_store.raw(part))
    if not rows:
        return
    box = layout.box()
    box.label(text="From the preset (kept as given)", icon="PRESET")
    for section, key, text in rows:
        row = box.row(align=True)
        row.label(text=f"{section}.{key} = {text}")
        op = row.operator("pse.config_key_reset", text="", icon="X")
        op.section, op.key = section, key


class PSE_PT_reference(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_reference"
    bl_label = "Reference & Measures"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        part = _part(context)
        s = part.pse
        layout.prop(s, "reference_mode")
        if s.reference_mode == "locators" or len(s.locators):
            box = layout.box()
            box.label(text=f"Locators ({len(s.locators)}; at least 6: 3-2-1)")
            for i, loc in enumerate(s.locators):
                _draw_located(box, part, loc, i, "LOCATOR")
            box.operator("pse.list_item_add", text="Add Locator", icon="ADD").which = "LOCATOR"
        box = layout.box()
        box.label(text=f"Measures ({len(s.measures)})")
        for i, m in enumerate(s.measures):
            col = _draw_located(box, part, m, i, "MEASURE")
            row = col.row(align=True)
            row.prop(m, "lsl")
            row.prop(m, "usl")
            col.prop_search(m, "mate", bpy.data, "objects", text="Gap to")
        box.operator("pse.list_item_add", text="Add Measure", icon="ADD").which = "MEASURE"
        summary = _summary(part)
        for name, m in ((summary or {}).get("measures") or {}).items():
            layout.label(text=f"{name}: mean {m['mean']:.3f}, std {m['std']:.3f} mm, Cpk {m['cpk']:.2f}, "
                              f"{m['ppm']:.0f} ppm out")


def _draw_located(layout, part, item, index, which):
    col = layout.column(align=True)
    row = col.row(align=True)
    row.prop(item, "label", text="")
    row.prop(item, "source", text="")
    op = row.operator("pse.list_item_remove", text="", icon="X")
    op.which, op.index = which, index
    if item.source == "GROUP":
        col.prop_search(item, "group", part, "vertex_groups", text="")
    else:
        col.prop(item, "point", text="")
    row = col.row(align=True)
    row.prop(item, "direction_kind", text="")
    if item.direction_kind == "VECTOR":
        row.prop(item, "direction", text="")
    return col


class PSE_PT_envelope(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_envelope"
    bl_label = "Envelope"

    def draw(self, context):
        layout = self.layout
        s = _part(context).pse
        layout.prop(s, "counts")
        layout.prop(s, "basis")
        if s.basis != "bezier":
            row = layout.row(align=True)
            row.prop(s, "degree_custom")
            sub = row.row(align=True)
            sub.enabled = s.degree_custom
            sub.prop(s, "degree", text="")
        layout.prop(s, "frame")
        layout.prop(s, "padding")
        layout.operator("pse.envelope_create", icon="LATTICE_DATA")
        row = layout.row(align=True)
        row.operator("pse.points_freeze", icon="FREEZE")
        row.operator("pse.points_unfreeze")
        part = _part(context)
        try:
            frozen = int(config_store.frozen_mask(part).sum())
        except ValueError as exc:
            layout.label(text=f"Frozen points: {exc}", icon="ERROR")
        else:
            if frozen:
                layout.label(text=f"{frozen} control points frozen")


class PSE_PT_zones(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_zones"
    bl_label = "Zones"

    def draw(self, context):
        layout = self.layout
        s = _part(context).pse
        layout.prop(s, "mode")
        layout.prop(s, "eta")
        layout.prop(s, "objective")
        layout.prop(s, "max_radius")
        layout.prop(s, "influence_groups")
        layout.operator("pse.zones_compute", icon="SPHERE")
        if s.has_zones:
            col = layout.column(align=True)
            col.label(text=f"Radius min {s.radius_min:.3f} mm")
            col.label(text=f"Radius mean {s.radius_mean:.3f} mm")
            col.label(text=f"Radius max {s.radius_max:.3f} mm")
            _draw_edit(layout, s)


def _draw_edit(layout, s) -> None:
    """Edit Control Net: start it, or show the edit's rho and keep / discard it."""
    if not s.editing:
        layout.operator("pse.edit_begin", icon="LATTICE_DATA")
        return
    box = layout.box()
    box.label(text=f"Edit rho {s.edit_rho:.3f}", icon="CHECKMARK" if s.edit_rho <= 1.0 else "ERROR")
    box.label(text="Every moved point inside its zone" if s.edit_inside else "A point is outside its zone",
              icon="CHECKMARK" if s.edit_inside else "ERROR")
    row = box.row(align=True)
    row.operator("pse.edit_end", text="Keep", icon="CHECKMARK").keep = True
    row.operator("pse.edit_end", text="Discard", icon="X").keep = False


class PSE_PT_variants(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_variants"
    bl_label = "Variants"

    def draw(self, context):
        layout = self.layout
        s = _part(context).pse
        layout.prop(s, "samples")
        layout.prop(s, "variants")
        layout.prop(s, "sampling")
        layout.prop(s, "seed")
        row = layout.row(align=True)
        row.prop(s, "use_target_yield")
        sub = row.row(align=True)
        sub.enabled = s.use_target_yield
        sub.prop(s, "target_yield", text="")
        layout.prop(s, "correlation_length")
        layout.operator("pse.variants_generate", icon="SHAPEKEY_DATA")
        if s.has_variants:
            col = layout.column(align=True)
            col.label(text=f"Part-level yield {100 * s.yield_value:.2f}%", icon="CHECKMARK")
            col.label(text=f"95% CI {100 * s.yield_lo:.2f} - {100 * s.yield_hi:.2f}%")
            if abs(s.calibration_factor - 1.0) > 1e-9:
                col.label(text=f"Calibration factor {s.calibration_factor:.4f}")
        layout.operator("pse.results_clear", icon="TRASH")


class PSE_PT_analysis(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_analysis"
    bl_label = "Analysis"

    def draw(self, context):
        layout = self.layout
        part = _part(context)
        s = part.pse
        layout.prop(s, "heatmap", expand=True)
        if s.has_variants:
            row = layout.row(align=True)
            row.prop(s, "exaggeration", text="Deformation ×")
            row.prop(s, "show_ghost", text="", icon="MESH_DATA")
        summary_now = _summary(part) if part.get(names.RESULTS) is not None else None
        if summary_now and summary_now.get("free_state"):
            layout.prop(s, "timeline_state", expand=True)
            fr, rs = summary_now["free_state"], summary_now["restrained_state"]
            col = layout.column(align=True)
            col.label(text=f"Free: yield {100 * fr['yield']:.2f}%, rho max {fr['rho_max']:.2f}")
            col.label(text=f"Restrained: yield {100 * rs['yield']:.2f}%, rho max {rs['rho_max']:.2f}")
        row = layout.row(align=True)
        row.operator_menu_enum("pse.operation_variants", "pattern", text="Operation Variants", icon="MOD_SIMPLEDEFORM")
        row.prop(s, "operations_to_limit", text="", icon="FULLSCREEN_ENTER")
        row.operator("pse.measured_fit", icon="SNAP_ON")
        results = part.get(names.RESULTS)
        summary = _summary(part) if results is not None else None
        if not summary:
            layout.label(text="Generate variants to see the analysis")
            return
        risk = summary.get("risk", {})
        col = layout.column(align=True)
        col.label(text=f"Max exceedance {100 * (risk.get('max_exceed_prob') or 0):.3f}%")
        col.label(text=f"Vertices at risk {risk.get('vertices_at_risk', 0)}")
        col.label(text=f"Min Cpk {risk.get('min_cpk') or 0:.2f}")
        ranking = summary.get("contributors", {}).get("ranking", [])
        if ranking:
            box = layout.box()
            box.label(text="Top contributors (riskiest region)")
            for c in ranking:
                i, j, k = c["ijk"]
                box.label(text=f"P{i}{j}{k}: {100 * c['share']:.1f}% of variance")


class PSE_PT_render(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_render"
    bl_label = "Render"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.label(text="Scrub the timeline: frame f shows variant f.")
        layout.label(text="Turntable renders: command line (pse_addon/cli.py).")


_cache = {}


def _summary(part):
    raw = part.get(names.RESULTS)
    text = raw.get("summary") if raw is not None else None
    if not text:
        return None
    key = (part.name, len(text), hash(text[:200]))
    if key not in _cache:
        import json
        _cache.clear()
        _cache[key] = json.loads(text)
    return _cache[key]


class _ConfigEdit:
    """An operator that edits the active part's stored configuration: ``edit(context, part, data)``
    changes the nested dict (returning False when there is nothing to do), which is then stored."""

    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        part = _part(context)
        if part is None:
            self.report({"ERROR"}, "select the part first")
            return {"CANCELLED"}
        data = config_store.raw(part)
        if self.edit(context, part, data) is False:
            return {"CANCELLED"}
        config_store.write(part, data)
        return {"FINISHED"}


_LISTS = [("LOCATOR", "Locator", ""), ("MEASURE", "Measure", "")]


def _list(data, which):
    return config_store.list_of(data, "locators" if which == "LOCATOR" else "measures")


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
    """Add a locator or a measure at the centre of the part"""

    bl_idname = "pse.list_item_add"
    bl_label = "Add"

    which: bpy.props.EnumProperty(items=_LISTS)

    def edit(self, context, part, data):
        mm = mm_per_unit(context.scene)
        centre = [round(sum(c[a] for c in part.bound_box) / 8 * mm, 3) for a in range(3)]
        items = _list(data, self.which)
        if self.which == "LOCATOR":
            items.append({"name": f"L{len(items) + 1}", "point": centre, "direction": "z"})
        else:
            items.append({"name": f"M{len(items) + 1}", "point": centre, "direction": "normal",
                          "lsl": -0.5, "usl": 0.5})


class PSE_OT_list_item_remove(_ConfigEdit, bpy.types.Operator):
    """Remove this locator or measure"""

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
        part = _part(context)
        if part is None or (self.section, self.key) not in config_store.NO_WIDGET:
            self.report({"ERROR"}, f"not a setting that can be reset here: {self.section}.{self.key}")
            return {"CANCELLED"}
        default = getattr(getattr(config_store.core.StudyConfig(), self.section), self.key)
        config_store.put(part, self.section, self.key, default)
        return {"FINISHED"}


CLASSES = (PSE_MT_presets, PSE_OT_region_add, PSE_OT_region_remove, PSE_OT_config_key_reset, PSE_OT_list_item_add,
           PSE_OT_list_item_remove, PSE_PT_part, PSE_PT_reference, PSE_PT_envelope,
           PSE_PT_zones, PSE_PT_variants, PSE_PT_analysis, PSE_PT_render)
