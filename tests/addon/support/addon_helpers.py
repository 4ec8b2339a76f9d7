"""Helpers of the add-on tests (imported after blender_env has set Blender up)."""

import importlib

import blender_env
import bpy
import numpy as np

PKG = blender_env.MODULE
ROOT = blender_env.ROOT


def ext(name):
    """A module of the installed extension, e.g. ext('core') or ext('pse_addon.scene.heatmap')."""
    return importlib.import_module(f"{PKG}.{name}")


def make_part(scene, geometry, name="hinge", mm_per_unit=1.0, samples=1500, variants=6):
    """The demo part as a mesh object, active, with small study settings."""
    scene.unit_settings.scale_length = mm_per_unit / 1000.0
    bm = ext("pse_addon.scene.mesh")
    obj = bm.create_part_object(name, geometry.vertices, geometry.faces, scene, geometry.groups)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    obj.pse.samples = samples
    obj.pse.variants = variants
    return obj


def evaluated(obj, frame=None):
    """Evaluated vertex positions (object space, scene units) and PSE_deviation colours."""
    if frame is not None:
        bpy.context.scene.frame_set(frame)
    dg = bpy.context.evaluated_depsgraph_get()
    e = obj.evaluated_get(dg)
    me = e.to_mesh()
    try:
        co = np.empty(len(me.vertices) * 3, dtype=np.float32)
        me.vertices.foreach_get("co", co)
        col = None
        attr = me.attributes.get("PSE_deviation")
        if attr is not None:
            col = np.empty(len(me.vertices) * 4, dtype=np.float32)
            attr.data.foreach_get("color", col)
            col = col.reshape(-1, 4)
        return co.reshape(-1, 3), col
    finally:
        e.to_mesh_clear()


def key_coordinates(obj, name):
    """Coordinates (V, 3) of shape key ``name`` of a mesh object, scene units."""
    kb = obj.data.shape_keys.key_blocks[name]
    co = np.empty(len(kb.data) * 3, dtype=np.float32)
    kb.data.foreach_get("co", co)
    return co.reshape(-1, 3)


def snapshot():
    """Names of everything a study could add or change, to check that nothing changed."""
    out = {
        "objects": sorted(o.name for o in bpy.data.objects),
        "meshes": sorted(m.name for m in bpy.data.meshes),
        "lattices": sorted(m.name for m in bpy.data.lattices),
        "actions": sorted(a.name for a in bpy.data.actions),
        "node_groups": sorted(n.name for n in bpy.data.node_groups),
    }
    for o in bpy.data.objects:
        if o.type == "MESH":
            me = o.data
            out[o.name] = {
                "attributes": sorted(a.name for a in me.attributes),
                "keys": [k.name for k in me.shape_keys.key_blocks] if me.shape_keys else [],
                "groups": [g.name for g in o.vertex_groups],
                "modifiers": [m.name for m in o.modifiers],
                "props": sorted(k for k in o.keys() if k != "pse"),   # the settings group appears on first read
            }
    return out

