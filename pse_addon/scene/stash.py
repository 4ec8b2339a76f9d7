"""Settings of the user's that a study changes, kept to be put back by Clear Results.

The first study on a part remembers the scene's frame range and current
frame, the Workbench colour type, and the mesh's active and render colour
attributes; later studies keep that first record, so Clear Results restores
what the user had before any study.
"""

from __future__ import annotations

from .. import names


def remember(part, scene) -> None:
    """Record the settings a study is about to change (once per part)."""
    if names.STASH in part:
        return
    me = part.data
    colors = me.color_attributes
    active = colors.active_color_name if colors.active_color is not None else ""
    render = [a.name for a in colors][colors.render_color_index] if 0 <= colors.render_color_index < len(colors) \
        else ""
    part[names.STASH] = {
        "scene": scene.name, "frame_start": scene.frame_start, "frame_end": scene.frame_end,
        "frame_current": scene.frame_current, "color_type": scene.display.shading.color_type,
        "active_color": active, "render_color": render,
    }


def restore(part, scenes) -> None:
    """Put back what :func:`remember` recorded, and forget it."""
    raw = part.get(names.STASH)
    if raw is None:
        return
    d = raw.to_dict() if hasattr(raw, "to_dict") else dict(raw)
    scene = scenes.get(d.get("scene", ""))
    if scene is not None:
        scene.frame_start, scene.frame_end = int(d["frame_start"]), int(d["frame_end"])
        scene.frame_current = int(d["frame_current"])
        scene.display.shading.color_type = d["color_type"]
    colors = part.data.color_attributes
    have = [a.name for a in colors]
    if d.get("active_color") in have:
        colors.active_color_name = d["active_color"]
    if d.get("render_color") in have:
        colors.render_color_index = have.index(d["render_color"])
    del part[names.STASH]
