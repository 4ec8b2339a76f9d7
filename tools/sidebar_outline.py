"""Write the sidebar as text (docs/sidebar.md): every PSE panel drawn on the demo part after a study,
with the recording layout of the add-on tests (the bpy module has no window to screenshot).

    .venv/bin/python tools/sidebar_outline.py [OUT.md]
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "addon" / "support"))

import blender_env  # noqa: E402  (isolated user folder, then bpy)

blender_env.install_from_repo()

import bpy  # noqa: E402
from addon_helpers import ext, make_part  # noqa: E402
from recording_layout import RecordingLayout, _Holder  # noqa: E402


class OutlineLayout(RecordingLayout):
    """A recording layout that also writes what a user would read, indented by container."""

    def __init__(self, lines, depth=0):
        super().__init__()
        self.lines, self.depth = lines, depth

    def _child(self, extra=0):
        child = OutlineLayout(self.lines, self.depth + extra)
        child.calls = self.calls
        return child

    def box(self):
        return self._child(1)

    def _put(self, text):
        self.lines.append("    " * self.depth + text)

    def label(self, text="", icon="NONE", **kw):
        super().label(text=text, icon=icon, **kw)
        if text:
            self._put(text)

    def prop(self, data, property, text=None, **kw):
        super().prop(data, property, text=text, **kw)
        rna = data.bl_rna.properties[property]
        value = getattr(data, property)
        if rna.type == "ENUM":
            value = rna.enum_items[value].name if value in rna.enum_items else value
        elif rna.type == "FLOAT" and getattr(rna, "array_length", 0) == 0:
            value = f"{value:.3f}"
        elif hasattr(value, "__len__") and not isinstance(value, str):
            value = " × ".join(f"{v:g}" for v in value)
        self._put(f"{text if text is not None else rna.name}: {value}")

    def prop_search(self, data, property, search_data, search_property, text=None, **kw):
        super().prop_search(data, property, search_data, search_property, text=text, **kw)
        self._put(f"{text if text is not None else data.bl_rna.properties[property].name}: "
                  f"{getattr(data, property) or '—'} (search)")

    def operator(self, operator, text=None, icon="NONE", **kw):
        props = super().operator(operator, text=text, icon=icon, **kw)
        module, _, name = operator.partition(".")
        if text == "":                         # an icon button (a list's + / -)
            self._put({"ADD": "[+]", "REMOVE": "[−]", "X": "[×]"}.get(icon, f"[{icon}]"))
        else:
            self._put(f"[ {text or getattr(bpy.types, f'{module.upper()}_OT_{name}').bl_label} ]")
        return props

    def operator_menu_enum(self, operator, property, text="", icon="NONE", **kw):
        super().operator_menu_enum(operator, property, text=text, icon=icon, **kw)
        self._put(f"[ {text} ▾ ]")

    def menu(self, menu, text="", icon="NONE", **kw):
        super().menu(menu, text=text, icon=icon, **kw)
        self._put(f"[ {text or 'Presets'} ▾ ]")

    def template_list(self, listtype_name, list_id, dataptr, propname, active_dataptr, active_propname, **kw):
        items = getattr(dataptr, propname)
        self._put(f"┌ list: {len(items)} rows")
        for i, item in enumerate(items):
            row = self._child()
            row.lines = []
            cls = getattr(bpy.types, listtype_name)
            cls.draw_item(None, bpy.context, row, dataptr, item, 0, active_dataptr, active_propname, i)
            mark = "▶" if i == getattr(active_dataptr, active_propname) else " "
            self._put(f"│{mark} " + "  ".join(x.strip() for x in row.lines))
        self._put("└")


def outline() -> str:
    scene = blender_env.fresh_scene()
    demo = ext("core").hinge_plate()                   # the built-in demo part itself (26,352 vertices)
    part = make_part(scene, demo, name="hinge_plate", samples=2000, variants=12)
    assert bpy.ops.pse.preset_apply(filepath=str(ROOT / "presets" / "hinge_plate_gap.toml")) == {"FINISHED"}
    part.pse.samples, part.pse.variants = 2000, 12
    assert bpy.ops.pse.region_add() == {"FINISHED"}
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    ui = ext("pse_addon.panels.sidebar")
    out = ["# The PSE sidebar, as drawn", "",
           "No Blender window can be had where this project is built (the `bpy` module draws no UI), so",
           "this is the sidebar recorded from every panel's `draw()` on the built-in demo part",
           f"({len(demo.vertices):,} vertices) after *Generate Variants* with the `hinge_plate_gap` preset",
           "(Q = 2000, K = 12) and one region (`make docs` runs `tools/sidebar_outline.py`; the same",
           "recording checks every name against Blender's RNA in `tests/addon/panels/test_panels.py`). Panels are",
           "split (label left, field right); ▸ marks a sub-panel, ┌ a list.", "", "```"]
    for cls in ui.CLASSES:
        if not issubclass(cls, bpy.types.Panel) or not cls.poll(bpy.context):
            continue
        sub = getattr(cls, "bl_parent_id", "")
        lines = []
        holder = _Holder(cls)
        holder.layout = OutlineLayout(lines, 1 if sub else 0)
        if hasattr(cls, "draw_header_preset"):
            header = OutlineLayout([], 0)
            holder_h = _Holder(cls)
            holder_h.layout = header
            cls.draw_header_preset(holder_h, bpy.context)
        cls.draw(holder, bpy.context)
        title = ("    ▸ " if sub else "▾ ") + cls.bl_label + ("                    [Presets ▾]" if hasattr(
            cls, "draw_header_preset") else "")
        out += [title] + ["  " + ln for ln in lines] + [""]
    out.append("```")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "sidebar.md"
    target.write_text(outline(), encoding="utf-8")
    print(f"wrote {target}")
