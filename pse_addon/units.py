"""Blender units <-> millimetres. The engine works in mm; a scene's unit scale
says how many metres one Blender unit is."""

from __future__ import annotations


def mm_per_unit(scene) -> float:
    """Millimetres per Blender unit in ``scene`` (scale_length is metres per unit)."""
    scale = float(scene.unit_settings.scale_length)
    if not scale > 0:
        raise ValueError(f"the scene's unit scale must be > 0, got {scale}")
    return 1000.0 * scale
