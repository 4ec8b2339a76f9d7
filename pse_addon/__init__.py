"""Blender side of PSE Variation: properties, operators, panels, scene bridge.

Everything that touches ``bpy`` lives here and reaches the engine with
``from .. import core``.
"""

import bpy

from . import edit_net, operators, operators_config, operators_edit, operators_export, preferences, props, ui

_CLASSES = (preferences.CLASSES + props.CLASSES + operators.CLASSES + operators_config.CLASSES
            + operators_edit.CLASSES + operators_export.CLASSES + ui.CLASSES)


def register():
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    props.register()
    edit_net.register()
    bpy.types.TOPBAR_MT_file_import.append(operators.menu_import)
    bpy.types.TOPBAR_MT_file_export.append(operators_export.menu_export)


def unregister():
    bpy.types.TOPBAR_MT_file_export.remove(operators_export.menu_export)
    bpy.types.TOPBAR_MT_file_import.remove(operators.menu_import)
    edit_net.unregister()
    props.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
