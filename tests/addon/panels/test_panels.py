"""Every panel and menu draws, in every state of the workflow, with each property, operator, menu
and icon checked against the registered RNA; region add / remove and every
heat-map choice exercised."""

import bpy
import pytest
from addon_helpers import ROOT, ext
from recording_layout import draw

names = ext("pse_addon.names")
UI = ext("pse_addon.panels.sidebar")
PANELS = [c for c in UI.CLASSES if issubclass(c, bpy.types.Panel)]
MENUS = [c for c in UI.CLASSES if issubclass(c, bpy.types.Menu)]


def draw_all(context):
    """Draw every panel whose poll passes and every menu; returns {panel: calls}."""
    drawn = {}
    for cls in PANELS:
        if cls.poll(context):
            drawn[cls.__name__] = draw(cls, context)
            if hasattr(cls, "draw_header_preset"):
                drawn[cls.__name__ + ".header"] = draw(cls, context, header_preset=True)
    for cls in MENUS:
        drawn[cls.__name__] = draw(cls, context)
    return drawn


def operators(drawn, panel):
    return {name for kind, name in drawn[panel] if kind in ("operator", "operator_menu_enum")}


def test_panels_draw_in_every_state(part, scene):
    ctx = bpy.context
    bpy.context.view_layer.objects.active = None
    assert list(draw_all(ctx)) == ["PSE_PT_part", "PSE_PT_part.header", "PSE_MT_presets"]   # no part yet
    bpy.context.view_layer.objects.active = part
    drawn = draw_all(ctx)
    assert {"PSE_PT_part", "PSE_PT_regions", "PSE_PT_reference", "PSE_PT_measures", "PSE_PT_envelope",
            "PSE_PT_zones", "PSE_PT_variants", "PSE_PT_analysis"} <= set(drawn)
    assert "pse.variants_generate" in operators(drawn, "PSE_PT_variants")
    # regions of every kind, each drawn as the list's active row
    for _ in range(4):
        assert bpy.ops.pse.region_add() == {"FINISHED"}
    assert part.pse.region_index == 3                        # the new region is the active row
    for region, kind in zip(part.pse.regions, ("LIMIT", "PROFILE", "LOWER_UPPER", "EXCLUDE")):
        region.kind = kind
    props = set()
    for i in range(4):
        part.pse.region_index = i
        drawn = draw_all(ctx)
        assert ("template_list", "PSE_UL_regions") in drawn["PSE_PT_regions"]
        props |= {name for kind, name in drawn["PSE_PT_regions"] if kind == "prop"}
    assert {"limit", "profile", "lower", "upper", "kind"} <= props
    assert bpy.ops.pse.region_remove(index=3) == {"FINISHED"} and len(part.pse.regions) == 3
    # envelope, then the lattice in Edit Mode (the panel follows the lattice's part)
    assert bpy.ops.pse.envelope_create() == {"FINISHED"}
    lat = bpy.data.objects[names.lattice_name(part.name)]
    bpy.context.view_layer.objects.active = lat
    bpy.ops.object.mode_set(mode="EDIT")
    drawn = draw_all(ctx)
    assert "pse.points_freeze" in operators(drawn, "PSE_PT_envelope")
    bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.objects.active = part
    for r in range(3):
        bpy.ops.pse.region_remove(index=0)
    assert bpy.ops.pse.zones_compute() == {"FINISHED"}
    drawn = draw_all(ctx)
    assert "pse.edit_begin" in operators(drawn, "PSE_PT_edit")
    # editing the control net: the panels follow the edit lattice's part, with Keep / Discard
    assert bpy.ops.pse.edit_begin() == {"FINISHED"}
    assert bpy.context.active_object.type == "LATTICE"
    drawn = draw_all(ctx)
    assert "pse.edit_end" in operators(drawn, "PSE_PT_edit") and "pse.edit_begin" not in operators(drawn, "PSE_PT_edit")
    assert any(kind == "label" and t.startswith("Edit rho") for kind, t in drawn["PSE_PT_edit"])
    assert bpy.ops.pse.edit_end(keep=False) == {"FINISHED"}
    draw_all(ctx)
    # a study with a fixture reference and measures, then its results
    assert bpy.ops.pse.preset_apply(filepath=str(ROOT / "presets" / "hinge_plate_gap.toml")) == {"FINISHED"}
    part.pse.samples, part.pse.variants = 200, 3
    drawn = draw_all(ctx)
    ref, measures = drawn["PSE_PT_reference"], drawn["PSE_PT_measures"]
    assert ("prop", "reference_mode") in ref and ("template_list", "PSE_UL_located") in measures
    assert sum(1 for c in measures if c == ("prop", "lsl")) == 1 and len(part.pse.measures) == 3
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    drawn = draw_all(ctx)
    labels = [t for kind, t in drawn["PSE_PT_reference"] if kind == "label"]
    assert any(t.startswith("gap_door_inner: mean") for t in labels)
    shares = [t for t in labels if t.strip().startswith("Cpk")]
    assert shares and not any(t.endswith(" 0 ppm out") for t in shares)          # an interval, never "0 ppm"
    assert all(("ppm out (95 % CI" in t) or ("out: below" in t and "ppm (95 %)" in t) for t in shares), shares
    assert ("prop", "exaggeration") in drawn["PSE_PT_analysis"]
    # every heat-map choice
    for choice in ("RISK", "STD", "DEVIATION"):
        part.pse.heatmap = choice
        attr = {"RISK": names.RISK, "STD": names.STD, "DEVIATION": names.DEVIATION}[choice]
        assert part.data.color_attributes.active_color_name == attr
        draw_all(ctx)
    part.pse.heatmap = "NONE"                                  # leaves the active attribute alone
    assert part.data.color_attributes.active_color_name == names.DEVIATION
    # keys without a widget are listed, and can be reset
    ext("pse_addon.properties.config_store").put(part, "zones", "sample_points", 500)
    drawn = draw_all(ctx)
    assert ("label", "zones.sample_points = 500") in drawn["PSE_PT_part"]
    assert bpy.ops.pse.config_key_reset(section="zones", key="sample_points") == {"FINISHED"}
    assert bpy.ops.pse.results_clear() == {"FINISHED"}
    draw_all(ctx)


def test_the_restrained_state_rows_draw(part):
    try:
        ext("core.reference.calculix").find_ccx()
    except ext("core.reference.calculix").CalculixError as exc:
        pytest.skip(str(exc))
    assert bpy.ops.pse.preset_apply(filepath=str(ROOT / "presets" / "hinge_plate_restrained.toml")) == {"FINISHED"}
    part.pse.samples, part.pse.variants = 100, 2
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    drawn = draw_all(bpy.context)
    assert part.pse.reference_mode == "restrained"            # shown as what runs, not as "nominal"
    assert ("template_list", "PSE_UL_located") in drawn["PSE_PT_fixture"]
    points = ext("pse_addon.properties.config_store").raw(part)["fixture"]["points"]
    assert len(part.pse.fixture_points) == len(points) > 6 and part.pse.fixture_points[0].label == points[0]["name"]
    assert ("prop", "kind") in drawn["PSE_PT_fixture"]
    assert ("prop", "timeline_state") in drawn["PSE_PT_analysis"]
    assert any(kind == "label" and t.startswith("Restrained: yield") for kind, t in drawn["PSE_PT_analysis"])


@pytest.mark.parametrize("body,message", [
    (lambda layout, s: layout.prop(s, "limt"), "has no property 'limt'"),
    (lambda layout, s: layout.operator("pse.zones_computer"), "unknown operator 'pse.zones_computer'"),
    (lambda layout, s: layout.label(text="x", icon="NOT_AN_ICON"), "unknown icon 'NOT_AN_ICON'"),
    (lambda layout, s: layout.menu("PSE_MT_nothing"), "unknown menu 'PSE_MT_nothing'"),
    (lambda layout, s: layout.template_list("PSE_UL_nothing", "", s, "regions", s, "region_index"),
     "unknown UIList 'PSE_UL_nothing'"),
    (lambda layout, s: layout.template_list("PSE_UL_regions", "", s, "regionz", s, "region_index"),
     "has no collection 'regionz'"),
    (lambda layout, s: setattr(layout.operator("pse.region_remove"), "idx", 1), "has no property 'idx'"),
])
def test_the_recording_layout_catches_typos(part, body, message):
    from recording_layout import DrawError

    class Broken:
        @staticmethod
        def draw(self, context):
            body(self.layout, context.active_object.pse)

    with pytest.raises(DrawError, match=message):
        draw(Broken, bpy.context)


def test_the_file_import_menu_entries_draw():
    from recording_layout import _Holder

    holder = _Holder(bpy.types.TOPBAR_MT_file_import)
    ext("pse_addon.operators.importing").menu_import(holder, bpy.context)
    assert [c for c in holder.layout.calls if c[0] == "operator"] == [("operator", "pse.import_cae"),
                                                                       ("operator", "pse.import_scan")]


def test_the_file_export_menu_entry_and_its_dialog_draw(part):
    from recording_layout import _Holder

    holder = _Holder(bpy.types.TOPBAR_MT_file_export)
    ext("pse_addon.operators.export").menu_export(holder, bpy.context)
    assert [c for c in holder.layout.calls if c[0] == "operator"] == [("operator", "pse.export_variants")]
    assert not bpy.ops.pse.export_variants.poll()                # no variants yet


def test_fixture_points_are_edited_in_the_stored_configuration(part):
    cs = ext("pse_addon.properties.config_store")
    part.pse.reference_mode = "restrained"
    assert bpy.ops.pse.list_item_add(which="FIXTURE") == {"FINISHED"}
    assert bpy.ops.pse.list_item_add(which="FIXTURE") == {"FINISHED"}
    assert part.pse.fixture_index == 1 and len(part.pse.fixture_points) == 2
    fp = part.pse.fixture_points[1]
    fp.kind = "clamp"
    fp.direction_kind = "y"
    stored = cs.raw(part)["fixture"]["points"]
    assert stored[1]["kind"] == "clamp" and stored[1]["direction"] == "y" and stored[1]["name"] == "F2"
    drawn = draw_all(bpy.context)
    assert ("prop", "kind") in drawn["PSE_PT_fixture"]
    assert bpy.ops.pse.list_item_remove(which="FIXTURE", index=0) == {"FINISHED"}
    assert [p["name"] for p in cs.raw(part)["fixture"]["points"]] == ["F2"]
