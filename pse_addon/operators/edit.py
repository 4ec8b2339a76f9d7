"""Operators of Edit Control Net: ``pse.edit_begin`` and ``pse.edit_end`` (keep or discard)."""

from __future__ import annotations

import bpy
from bpy.props import BoolProperty

from ..active import active_part
from ..edit import session as edit_net
from .study import PSEOperator


class PSE_OT_edit_begin(PSEOperator, bpy.types.Operator):
    """Make the envelope the part's live control: moving a lattice point deforms the part by the
    exact PSE map, with its rho and a red sphere for a point outside its zone"""

    bl_idname = "pse.edit_begin"
    bl_label = "Edit Control Net"
    bl_options = {"REGISTER"}        # undo cannot take back a session; End Edit (Discard) can

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and part.mode == "OBJECT" and part.pse.has_zones and not part.pse.editing

    def run(self, context, progress):
        part = active_part(context)
        if part is None:
            raise ValueError("select the part (a mesh object with zones)")
        edit_net.begin(context, part)
        self.report({"INFO"}, f"editing the control net of '{part.name}': move its points "
                              "(Tab for Edit Mode, G to grab), then Keep or Discard")
        return {"FINISHED"}


class PSE_OT_edit_end(PSEOperator, bpy.types.Operator):
    """Stop editing the control net: keep the edit as a shape key PSE_edit_NNN, or discard it and
    leave the part as it was"""

    bl_idname = "pse.edit_end"
    bl_label = "End Edit"
    bl_options = {"REGISTER"}

    keep: BoolProperty(name="Keep", default=True,
                       description="Store the edited shape as a shape key (off: discard it)")

    @classmethod
    def poll(cls, context):
        part = active_part(context)
        return part is not None and part.pse.editing

    def run(self, context, progress):
        part = active_part(context)
        if part is None or edit_net.session_of(part) is None:
            if part is not None:
                part.pse.editing = False            # a session lost with a reloaded file
            raise ValueError("no control net is being edited")
        session = edit_net.session_of(part)
        rho, inside = session.rho, session.inside
        kept = edit_net.end(context, part, self.keep)
        if kept:
            where = "inside its zones" if inside else "outside its zones"
            self.report({"INFO"}, f"kept the edit as '{kept}' (rho = {rho:.3f}, {where})")
        else:
            self.report({"INFO"}, "edit discarded: the part is as before")
        return {"FINISHED"}


CLASSES = (PSE_OT_edit_begin, PSE_OT_edit_end)
