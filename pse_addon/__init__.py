"""Blender side of PSE Variation: properties, operators, panels, scene bridge.

Everything that touches ``bpy`` lives here and reaches the engine with
``from .. import core``.
"""

import bpy

from . import operators, preferences, props, ui

_CLASSES = preferences.CLASSES + props.CLASSES + operators.CLASSES + ui.CLASSES


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    props.register()
    bpy.types.TOPBAR_MT_file_import.append(operators.menu_import)


def unregister():
    bpy.types.TOPBAR_MT_file_import.remove(operators.menu_import)
    props.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
