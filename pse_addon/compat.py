"""Differences between the supported Blender versions (4.2 LTS to 5.0), in one place."""

from __future__ import annotations

import bpy

VERSION = bpy.app.version


def set_ffmpeg_output(image_settings) -> None:
    """Select FFMPEG video output (5.0 first needs ``media_type = 'VIDEO'``)."""
    if hasattr(image_settings, "media_type"):
        image_settings.media_type = "VIDEO"
    image_settings.file_format = "FFMPEG"


def fcurve(action, datablock, data_path: str, index: int = 0):
    """An F-curve of ``action`` animating ``datablock`` (layered actions in 4.4+)."""
    if hasattr(action, "fcurve_ensure_for_datablock"):
        return action.fcurve_ensure_for_datablock(datablock, data_path, index=index)
    fc = action.fcurves.find(data_path, index=index)  # pragma: no cover - Blender < 4.4
    return fc or action.fcurves.new(data_path, index=index)


def new_unassigned_fcurves(action, datablock, data_paths):
    """F-curves of ``action`` for ``datablock`` without assigning the action to it.

    Layered actions (4.4+): a slot for the datablock's ID type, one layer and
    keyframe strip, and the F-curves in its channel bag. Before 4.4: the
    action's own F-curves. Returns (F-curves, slot or None).
    """
    if hasattr(action, "layers"):
        slot = action.slots.new(id_type=datablock.id_type, name=datablock.name)
        strip = action.layers.new("PSE").strips.new(type="KEYFRAME")
        bag = strip.channelbag(slot, ensure=True)
        return [bag.fcurves.new(p, index=0) for p in data_paths], slot
    return [action.fcurves.new(p, index=0) for p in data_paths], None  # pragma: no cover - Blender < 4.4


def nla_strip(track, name, start, action, slot):
    """An NLA strip of ``action`` on ``track`` (with its slot where actions have slots)."""
    strip = track.strips.new(name, int(start), action)
    if slot is not None and hasattr(strip, "action_slot"):
        strip.action_slot = slot
    return strip


def interpolation_value(name: str) -> int:
    """Integer of a keyframe interpolation enum item, for ``foreach_set``."""
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    return [i.identifier for i in items].index(name)


def new_socket(tree, name: str, in_out: str, socket_type: str):
    """Add a group input / output socket (node tree interface API)."""
    return tree.interface.new_socket(name=name, in_out=in_out, socket_type=socket_type)


def strips(sequence_editor):
    """The strip collection of a sequence editor (``strips`` in 5.0, ``sequences`` before)."""
    if hasattr(sequence_editor, "strips"):
        return sequence_editor.strips
    return sequence_editor.sequences  # pragma: no cover - Blender < 4.4


def enable_nodes(datablock) -> None:
    """Node-based shading of a material or world (always on in 5.0, where ``use_nodes`` is deprecated)."""
    if VERSION < (5, 0, 0) or datablock.node_tree is None:
        datablock.use_nodes = True
