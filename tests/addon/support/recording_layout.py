"""A stand-in for ``bpy.types.UILayout`` that records what a panel draws and checks every property,
operator, menu and icon name against the registered RNA, so a typo or a renamed property fails
the test suite (the bpy module has no window, so ``draw()`` never runs otherwise)."""

from __future__ import annotations

import bpy

_ICONS = None


def icons() -> set:
    global _ICONS
    if _ICONS is None:
        _ICONS = set(bpy.types.UILayout.bl_rna.functions["prop"].parameters["icon"].enum_items.keys())
    return _ICONS


class DrawError(AssertionError):
    pass


def _operator_class(idname: str):
    module, _, name = idname.partition(".")
    return getattr(bpy.types, f"{module.upper()}_OT_{name}", None)


def _operator_properties(idname: str) -> set:
    module, _, name = idname.partition(".")
    return set(getattr(getattr(bpy.ops, module), name).get_rna_type().properties.keys())


class _Props:
    """The properties object ``layout.operator`` returns: only the operator's own properties can be set."""

    def __init__(self, idname, cls):
        object.__setattr__(self, "_idname", idname)
        object.__setattr__(self, "_names", _operator_properties(idname))

    def __setattr__(self, key, value):
        if key not in self._names:
            raise DrawError(f"operator {self._idname} has no property '{key}'")
        object.__setattr__(self, key, value)


class RecordingLayout:
    """Records calls; checks names. ``calls`` collects (kind, name) for assertions."""

    def __init__(self, calls=None):
        self.calls = [] if calls is None else calls
        self.enabled = True
        self.active = True
        self.alert = False
        self.use_property_split = False
        self.use_property_decorate = False
        self.scale_y = 1.0
        self.alignment = "EXPAND"

    # ---------------------------------------------------------------- containers
    def _child(self):
        return RecordingLayout(self.calls)

    def row(self, align=False, heading="", heading_ctxt="", translate=True):
        return self._child()

    def column(self, align=False, heading="", heading_ctxt="", translate=True):
        return self._child()

    def box(self):
        return self._child()

    def split(self, factor=0.0, align=False):
        return self._child()

    def grid_flow(self, **kw):
        return self._child()

    def column_flow(self, columns=0, align=False):
        return self._child()

    def separator(self, factor=1.0, type="AUTO"):
        self.calls.append(("separator", ""))

    # ---------------------------------------------------------------- items
    def _icon(self, icon):
        if icon not in ("", "NONE") and icon not in icons():
            raise DrawError(f"unknown icon '{icon}'")

    def label(self, text="", text_ctxt="", translate=True, icon="NONE", icon_value=0):
        self._icon(icon)
        self.calls.append(("label", text))

    def prop(self, data, property, text=None, text_ctxt="", translate=True, icon="NONE", expand=False,
             slider=False, toggle=-1, icon_only=False, event=False, full_event=False, emboss=True, index=-1,
             icon_value=0, invert_checkbox=False, placeholder=""):
        self._icon(icon)
        if property not in data.bl_rna.properties.keys():
            raise DrawError(f"{type(data).__name__} has no property '{property}'")
        getattr(data, property)                    # the getter runs (a view of the stored configuration)
        self.calls.append(("prop", property))

    def prop_search(self, data, property, search_data, search_property, text=None, text_ctxt="",
                    translate=True, icon="NONE", results_are_suggestions=False, item_search_property=""):
        self._icon(icon)
        if property not in data.bl_rna.properties.keys():
            raise DrawError(f"{type(data).__name__} has no property '{property}'")
        if search_property not in search_data.bl_rna.properties.keys():
            raise DrawError(f"{type(search_data).__name__} has no collection '{search_property}'")
        self.calls.append(("prop_search", property))

    def operator(self, operator, text=None, text_ctxt="", translate=True, icon="NONE", emboss=True,
                 depress=False, icon_value=0):
        self._icon(icon)
        cls = _operator_class(operator)
        if cls is None:
            raise DrawError(f"unknown operator '{operator}'")
        self.calls.append(("operator", operator))
        return _Props(operator, cls)

    def operator_menu_enum(self, operator, property, text="", text_ctxt="", translate=True, icon="NONE"):
        self._icon(icon)
        cls = _operator_class(operator)
        if cls is None:
            raise DrawError(f"unknown operator '{operator}'")
        if property not in _operator_properties(operator):
            raise DrawError(f"operator {operator} has no property '{property}'")
        self.calls.append(("operator_menu_enum", operator))

    def template_list(self, listtype_name, list_id, dataptr, propname, active_dataptr, active_propname,
                      item_dyntip_propname="", rows=5, maxrows=5, type="DEFAULT", columns=9, sort_reverse=False,
                      sort_lock=False):
        """A UIList: the class must be registered, the collection and the active index must exist; every
        row is drawn (as Blender does) with its draw_item into the same recording."""
        cls = getattr(bpy.types, listtype_name, None)
        if cls is None or not issubclass(cls, bpy.types.UIList):
            raise DrawError(f"unknown UIList '{listtype_name}'")
        props = dataptr.bl_rna.properties
        if propname not in props.keys() or props[propname].type != "COLLECTION":
            raise DrawError(f"{dataptr.__class__.__name__} has no collection '{propname}'")
        active = active_dataptr.bl_rna.properties
        if active_propname not in active.keys() or active[active_propname].type != "INT":
            raise DrawError(f"{active_dataptr.__class__.__name__} has no int property '{active_propname}'")
        self.calls.append(("template_list", listtype_name))
        for index, item in enumerate(getattr(dataptr, propname)):
            cls.draw_item(None, bpy.context, self._child(), dataptr, item, 0, active_dataptr, active_propname,
                          index)

    def menu(self, menu, text="", text_ctxt="", translate=True, icon="NONE", icon_value=0):
        self._icon(icon)
        if not hasattr(bpy.types, menu):
            raise DrawError(f"unknown menu '{menu}'")
        self.calls.append(("menu", menu))


class _Holder:
    """``self`` for a draw(): the layout, plus what Menu.path_menu needs."""

    def __init__(self, cls):
        self.layout = RecordingLayout()
        self.bl_idname = getattr(cls, "bl_idname", cls.__name__)

    def path_menu(self, searchpaths, operator, **kw):
        if _operator_class(operator) is None:
            raise DrawError(f"unknown operator '{operator}' in path_menu")
        for path in searchpaths:
            assert isinstance(path, str)
        self.layout.calls.append(("path_menu", operator))


def draw(cls, context, header_preset=False) -> list:
    """Run ``cls.draw`` (or ``draw_header_preset``) with a recording layout; returns the calls."""
    holder = _Holder(cls)
    fn = cls.draw_header_preset if header_preset else cls.draw
    fn(holder, context)
    return holder.layout.calls
