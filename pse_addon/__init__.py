"""Blender side of PSE Variation (properties, operators, panels, scene bridge).

Filled by the extension issue; everything that touches ``bpy`` lives here and
reaches the engine with ``from .. import core``.
"""
