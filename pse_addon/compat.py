"""Differences between the supported Blender versions (4.2 LTS to 5.0), in one place."""

from __future__ import annotations

import bpy

VERSION = bpy.app.version


def eevee_engine() -> str:
    """Render engine identifier of EEVEE (renamed back to BLENDER_EEVEE in 5.0)."""
    return "BLENDER_EEVEE" if VERSION >= (5, 0, 0) else "BLENDER_EEVEE_NEXT"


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
