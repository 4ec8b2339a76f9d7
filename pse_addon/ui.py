"""The sidebar tab "PSE" in the 3D viewport: panels in the order of the workflow."""

from __future__ import annotations

import bpy

from . import names, presets, store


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
            sub = row.row(align=True)
            sub.enabled = not r.exclude
            sub.prop(r, "limit", text="mm")
            row.prop(r, "exclude", text="", icon="CANCEL")
            op = row.operator("pse.region_remove", text="", icon="X")
            op.index = i
        box.operator("pse.region_add", text="Add Region", icon="ADD")


class PSE_PT_envelope(_Panel, bpy.types.Panel):
    bl_idname = "PSE_PT_envelope"
    bl_label = "Envelope"

    def draw(self, context):
        layout = self.layout
        s = _part(context).pse
        layout.prop(s, "counts")
        layout.prop(s, "basis")
        if s.basis != "bezier":
            layout.prop(s, "degree")
        layout.prop(s, "frame")
        layout.prop(s, "padding")
        layout.operator("pse.envelope_create", icon="LATTICE_DATA")
        row = layout.row(align=True)
        row.operator("pse.points_freeze", icon="FREEZE")
        row.operator("pse.points_unfreeze")
        part = _part(context)
        frozen = store.frozen_list(part, tuple(s.counts))
        if frozen:
            layout.label(text=f"{len(frozen)} control points frozen")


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
        row = layout.row(align=True)
        row.operator_menu_enum("pse.operation_variants", "pattern", text="Operation Variants", icon="MOD_SIMPLEDEFORM")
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


class PSE_OT_region_add(bpy.types.Operator):
    """Add a tolerance region from a vertex group"""

    bl_idname = "pse.region_add"
    bl_label = "Add Region"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        part = _part(context)
        if part is None:
            self.report({"ERROR"}, "select the part first")
            return {"CANCELLED"}
        r = part.pse.regions.add()
        groups = [g.name for g in part.vertex_groups if not g.name.startswith(names.PREFIX)]
        r.group = groups[0] if groups else ""
        return {"FINISHED"}


class PSE_OT_region_remove(bpy.types.Operator):
    """Remove this tolerance region"""

    bl_idname = "pse.region_remove"
    bl_label = "Remove Region"
    bl_options = {"REGISTER", "UNDO"}

    index: bpy.props.IntProperty()

    def execute(self, context):
        part = _part(context)
        if part is None or not 0 <= self.index < len(part.pse.regions):
            return {"CANCELLED"}
        part.pse.regions.remove(self.index)
        return {"FINISHED"}


CLASSES = (PSE_MT_presets, PSE_OT_region_add, PSE_OT_region_remove, PSE_PT_part, PSE_PT_envelope,
           PSE_PT_zones, PSE_PT_variants, PSE_PT_analysis, PSE_PT_render)
