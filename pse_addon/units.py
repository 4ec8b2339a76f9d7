"""Blender units <-> millimetres. The engine works in mm; a scene's unit scale
says how many metres one Blender unit is."""

from __future__ import annotations


def mm_per_unit(scene) -> float:
    """Millimetres per Blender unit in ``scene`` (scale_length is metres per unit).

    ``scale_length`` is a float32 property: its shortest decimal (0.001, not
    0.0010000000475) is what the user set, so 1 unit = 1 mm exactly."""
    import numpy as np

    scale = float(np.format_float_positional(np.float32(scene.unit_settings.scale_length), unique=True, trim="-"))
    if not scale > 0:
        raise ValueError(f"the scene's unit scale must be > 0, got {scale}")
    return 1000.0 * scale
