"""Which part the panels and operators act on: the one place that answers it.

The part is the active mesh object; with one of the part's own lattices active (its envelope or
its Edit Control Net lattice, both tagged with the part's name) it is that lattice's part, so that
the sidebar keeps showing the part while its control net is being moved.
"""

from __future__ import annotations

import bpy

from . import names


def active_part(context):
    """The part of ``context`` (a mesh object), or None."""
    obj = context.active_object
    if obj is None:
        return None
    if obj.type == "LATTICE":
        owner = obj.get(names.PART)
        return bpy.data.objects.get(owner) if isinstance(owner, str) else None
    return obj if obj.type == "MESH" else None


def required_part(context):
    """The active mesh object, ready for a study step.

    Raises
    ------
    ValueError
        Naming what is wrong: nothing active, another kind of object, or not in Object Mode.
    """
    obj = context.active_object
    if obj is None:
        raise ValueError("no active object: select the part (a mesh object)")
    if obj.type != "MESH":
        raise ValueError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh: select the part (a mesh object)")
    if obj.mode != "OBJECT":
        raise ValueError("switch the part to Object Mode first")
    return obj
