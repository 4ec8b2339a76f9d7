"""The sidebar tab "PSE" in the 3D viewport: panels in the order of the workflow, each with
split property layouts (label left, field right, nothing truncated at the default sidebar width),
lists (UIList) for regions, locators, measures and fixture points, and sub-panels where a panel
would grow long."""

from __future__ import annotations

import json

import bpy

from ... import core
from .. import names
from ..active import active_part
from ..properties import config_store, presets


def _split(layout):
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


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
        return active_part(context) is not None


# ------------------------------------------------------------------------------- lists
class PSE_UL_regions(bpy.types.UIList):
    """Tolerance regions: vertex group and kind per row (the active row's limits below the list)."""

    bl_idname = "PSE_UL_regions"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.label(text=item.group or "(no group)", icon="GROUP_VERTEX")
        row.label(text=item.bl_rna.properties["kind"].enum_items[item.kind].name)


class PSE_UL_located(bpy.types.UIList):
    """Locators, measures and fixture points: name and where (the active row's details below)."""

    bl_idname = "PSE_UL_located"

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.label(text=item.label or f"#{index + 1}", icon="EMPTY_SINGLE_ARROW")
        where = item.group if item.source == "GROUP" else ", ".join(f"{c:g}" for c in item.point)
        row.label(text=where)


def _list(layout, data, collection, index, which):
    """A list with add / remove buttons beside it; returns the active item (or None)."""
    row = layout.row()
    row.template_list("PSE_UL_regions" if which == "REGION" else "PSE_UL_located", which.lower(),
                      data, collection, data, index, rows=3)
    col = row.column(align=True)
    items = getattr(data, collection)
    active = getattr(data, index)
    if which == "REGION":
        col.operator("pse.region_add", text="", icon="ADD")
        op = col.operator("pse.region_remove", text="", icon="REMOVE")
        op.index = active
    else:
        col.operator("pse.list_item_add", text="", icon="ADD").which = which
        op = col.operator("pse.list_item_remove", text="", icon="REMOVE")
        op.which, op.index = which, active
    return items[active] if 0 <= active < len(items) else None


# ------------------------------------------------------------------------------- panels
class PSE_PT_part(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_part"
    bl_label = "Part & Tolerance"

    @classmethod
    def poll(cls, context):
        return True

    def draw_header_preset(self, context):
        self.layout.menu("PSE_MT_presets", text="", icon="PRESET")

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        if part is None:
            layout.label(text="Select the part (a mesh object)", icon="INFO")
            return
        s = part.pse
        col = layout.column(align=True)
        col.label(text=f"{part.name}: {len(part.data.vertices)} vertices", icon="MESH_DATA")
        mm = context.scene.unit_settings.scale_length * 1000.0
        col.label(text=f"1 unit = {mm:g} mm")
        layout.prop(s, "tolerance_kind", text="Tolerance")
        if s.tolerance_kind == "LIMIT":
            layout.prop(s, "limit", text="Limit")
        elif s.tolerance_kind == "PROFILE":
            layout.prop(s, "profile", text="Zone width")
        else:
            col = layout.column(align=True)
            col.prop(s, "lower", text="Lower")
            col.prop(s, "upper", text="Upper")
        _draw_no_widget(layout, part)


class PSE_PT_regions(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_regions"
    bl_label = "Regions"
    bl_parent_id = "PSE_PT_part"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        s = part.pse
        r = _list(layout, s, "regions", "region_index", "REGION")
        if r is None:
            layout.label(text="Vertex groups with their own limits, or excluded")
            return
        layout.prop_search(r, "group", part, "vertex_groups", text="Group")
        layout.prop(r, "kind", text="Kind")
        if r.kind == "LIMIT":
            layout.prop(r, "limit", text="Limit")
        elif r.kind == "PROFILE":
            layout.prop(r, "profile", text="Zone width")
        elif r.kind == "LOWER_UPPER":
            col = layout.column(align=True)
            col.prop(r, "lower", text="Lower")
            col.prop(r, "upper", text="Upper")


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
        layout = _split(self.layout)
        part = active_part(context)
        layout.prop(part.pse, "reference_mode", text="Reference")
        summary = _summary(part)
        for name, m in ((summary or {}).get("measures") or {}).items():
            col = layout.column(align=True)
            col.label(text=f"{name}: mean {m['mean']:.3f}, std {m['std']:.3f} mm")
            col.label(text=f"   Cpk {m['cpk']:.2f}, {core.reference.measures.out_of_spec_text(m)}")


def _draw_located(layout, part, item):
    """The active locator, measure or fixture point: name, where, direction."""
    layout.prop(item, "label", text="Name")
    layout.prop(item, "source", text="At")
    if item.source == "GROUP":
        layout.prop_search(item, "group", part, "vertex_groups", text="Group")
    else:
        layout.prop(item, "point", text="Point")
    layout.prop(item, "direction_kind", text="Direction")
    if item.direction_kind == "VECTOR":
        layout.prop(item, "direction", text="Vector")


class PSE_PT_locators(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_locators"
    bl_label = "Locators"
    bl_parent_id = "PSE_PT_reference"

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and (part.pse.reference_mode == "locators" or len(part.pse.locators) > 0)

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        item = _list(layout, part.pse, "locators", "locator_index", "LOCATOR")
        layout.label(text=f"{len(part.pse.locators)} locators (at least 6: 3-2-1)")
        if item is not None:
            _draw_located(layout, part, item)


class PSE_PT_fixture(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_fixture"
    bl_label = "Fixture"
    bl_parent_id = "PSE_PT_reference"

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and (part.pse.reference_mode == "restrained" or len(part.pse.fixture_points) > 0)

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        item = _list(layout, part.pse, "fixture_points", "fixture_index", "FIXTURE")
        if item is not None:
            layout.prop(item, "kind", text="Kind")
            _draw_located(layout, part, item)


class PSE_PT_measures(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_measures"
    bl_label = "Measures"
    bl_parent_id = "PSE_PT_reference"

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        item = _list(layout, part.pse, "measures", "measure_index", "MEASURE")
        if item is None:
            return
        _draw_located(layout, part, item)
        col = layout.column(align=True)
        col.prop(item, "lsl", text="LSL")
        col.prop(item, "usl", text="USL")
        layout.prop_search(item, "mate", bpy.data, "objects", text="Gap to")


class PSE_PT_envelope(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_envelope"
    bl_label = "Envelope"

    def draw(self, context):
        layout = _split(self.layout)
        s = active_part(context).pse
        layout.prop(s, "counts", text="Points")
        layout.prop(s, "basis", text="Basis")
        if s.basis != "bezier":
            layout.prop(s, "degree_custom", text="Set Degree")
            sub = layout.column()
            sub.enabled = s.degree_custom
            sub.prop(s, "degree", text="Degree")
        layout.prop(s, "frame", text="Frame")
        layout.prop(s, "padding", text="Padding")
        layout.operator("pse.envelope_create", icon="LATTICE_DATA")
        row = layout.row(align=True)
        row.operator("pse.points_freeze", text="Freeze", icon="FREEZE")
        row.operator("pse.points_unfreeze", text="Unfreeze")
        part = active_part(context)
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
        layout = _split(self.layout)
        s = active_part(context).pse
        layout.prop(s, "mode", text="Mode")
        layout.prop(s, "eta", text="Eta")
        layout.prop(s, "objective", text="Objective")
        layout.prop(s, "max_radius", text="Max Radius")
        layout.prop(s, "influence_groups", text="Influence Groups")
        layout.operator("pse.zones_compute", icon="SPHERE")
        if s.has_zones:
            col = layout.column(align=True)
            col.label(text=f"Radius min {s.radius_min:.3f} mm")
            col.label(text=f"Radius mean {s.radius_mean:.3f} mm")
            col.label(text=f"Radius max {s.radius_max:.3f} mm")


class PSE_PT_edit(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_edit"
    bl_label = "Edit Control Net"
    bl_parent_id = "PSE_PT_zones"

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and part.pse.has_zones

    def draw(self, context):
        _draw_edit(self.layout, active_part(context).pse)


def _draw_edit(layout, s) -> None:
    """Edit Control Net: start it, or show the edit's rho and keep / discard it."""
    if not s.editing:
        layout.label(text="Move lattice points, the part follows")
        layout.operator("pse.edit_begin", icon="LATTICE_DATA")
        return
    col = layout.column(align=True)
    col.label(text=f"Edit rho {s.edit_rho:.3f}", icon="CHECKMARK" if s.edit_rho <= 1.0 else "ERROR")
    col.label(text="Moved points inside their zones" if s.edit_inside else "A point is outside its zone",
              icon="CHECKMARK" if s.edit_inside else "ERROR")
    row = layout.row(align=True)
    row.operator("pse.edit_end", text="Keep", icon="CHECKMARK").keep = True
    row.operator("pse.edit_end", text="Discard", icon="X").keep = False


class PSE_PT_variants(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_variants"
    bl_label = "Variants"

    def draw(self, context):
        layout = _split(self.layout)
        s = active_part(context).pse
        col = layout.column(align=True)
        col.prop(s, "samples", text="Samples")
        col.prop(s, "variants", text="Kept")
        layout.prop(s, "sampling", text="Sampling")
        layout.prop(s, "seed", text="Seed")
        layout.prop(s, "use_target_yield", text="Calibrate")
        sub = layout.column()
        sub.enabled = s.use_target_yield
        sub.prop(s, "target_yield", text="Target Yield")
        layout.prop(s, "correlation_length", text="Correlation")
        layout.operator("pse.variants_generate", icon="SHAPEKEY_DATA")
        if s.has_variants:
            col = layout.column(align=True)
            col.label(text=f"Yield {100 * s.yield_value:.2f}%", icon="CHECKMARK")
            col.label(text=f"95% CI {100 * s.yield_lo:.2f} - {100 * s.yield_hi:.2f}%")
            if abs(s.calibration_factor - 1.0) > 1e-9:
                col.label(text=f"Calibration factor {s.calibration_factor:.4f}")
        layout.operator("pse.results_clear", icon="TRASH")


class PSE_PT_analysis(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_analysis"
    bl_label = "Analysis"

    def draw(self, context):
        layout = _split(self.layout)
        part = active_part(context)
        s = part.pse
        layout.prop(s, "heatmap", text="Heat Map")
        if s.has_variants:
            layout.prop(s, "exaggeration", text="Deformation ×")
            layout.prop(s, "show_ghost", text="Nominal Ghost")
        summary = _summary(part)
        if summary and summary.get("free_state"):
            layout.prop(s, "timeline_state", text="Timeline")
            fr, rs = summary["free_state"], summary["restrained_state"]
            col = layout.column(align=True)
            col.label(text=f"Free: yield {100 * fr['yield']:.2f}%, rho {fr['rho_max']:.2f}")
            col.label(text=f"Restrained: yield {100 * rs['yield']:.2f}%, rho {rs['rho_max']:.2f}")
        layout.prop(s, "operations_to_limit", text="To the Limit")
        layout.operator_menu_enum("pse.operation_variants", "pattern", text="Operation Variants",
                                  icon="MOD_SIMPLEDEFORM")
        layout.operator("pse.measured_fit", icon="SNAP_ON")
        if not summary:
            layout.label(text="Generate variants to see the analysis")


class PSE_PT_risk(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_risk"
    bl_label = "Risk & Contributors"
    bl_parent_id = "PSE_PT_analysis"

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and _summary(part) is not None

    def draw(self, context):
        layout = self.layout
        summary = _summary(active_part(context))
        risk = summary.get("risk", {})
        col = layout.column(align=True)
        col.label(text=f"Max exceedance {100 * (risk.get('max_exceed_prob') or 0):.3f}%")
        col.label(text=f"Vertices at risk {risk.get('vertices_at_risk', 0)}")
        col.label(text=f"Min Cpk {risk.get('min_cpk') or 0:.2f}")
        ranking = summary.get("contributors", {}).get("ranking", [])
        if ranking:
            col = layout.column(align=True)
            col.label(text="Top contributors (riskiest region)")
            for c in ranking:
                i, j, k = c["ijk"]
                col.label(text=f"P{i}{j}{k}: {100 * c['share']:.1f}% of variance")


class PSE_PT_render(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_render"
    bl_label = "Render & Export"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        col.label(text="Scrub the timeline: frame f")
        col.label(text="shows variant f.")
        col.label(text="Turntables: the command line")
        layout.operator("pse.export_variants", text="Export Variants...", icon="EXPORT")


_cache = {}


def _summary(part):
    raw = part.get(names.RESULTS)
    text = raw.get("summary") if raw is not None else None
    if not text:
        return None
    key = (part.name, len(text), hash(text[:200]))
    if key not in _cache:
        _cache.clear()
        _cache[key] = json.loads(text)
    return _cache[key]


CLASSES = (PSE_MT_presets, PSE_UL_regions, PSE_UL_located, PSE_PT_part, PSE_PT_regions, PSE_PT_reference,
           PSE_PT_locators, PSE_PT_fixture, PSE_PT_measures, PSE_PT_envelope, PSE_PT_zones, PSE_PT_edit,
           PSE_PT_variants, PSE_PT_analysis, PSE_PT_risk, PSE_PT_render)
