"""The nominal ghost: a wireframe copy of the part's nominal shape (its basis), parented to it, so
an exaggerated variant is seen against the nominal. Shown in the turntable; a panel toggle."""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from . import names
from .bridge_mesh import collection_of, faces_of, new_mesh


def write_ghost(part, show: bool = True):
    """Create (or refresh) the ghost of ``part``: its basis shape, no modifiers, drawn as wire."""
    remove_ghost(part)
    me = part.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    key = me.shape_keys
    (key.reference_key.data if key is not None else me.vertices).foreach_get("co", co)
    # A new mesh from the arrays (a copy of the part's mesh would bring its keys and their animation).
    ghost_mesh = new_mesh(names.ghost_name(part.name), co.reshape(-1, 3), faces_of(me))
    obj = bpy.data.objects.new(names.ghost_name(part.name), ghost_mesh)
    collection_of(part).objects.link(obj)
    obj.parent = part
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.display_type = "WIRE"
    obj.hide_select = True
    # Renders ignore display_type: the ghost is the nominal's outline (boundary edges: the part's edge
    # and its holes) as thin tubes, made by Geometry Nodes so that a plain Blender renders it too.
    size = float(np.ptp(co.reshape(-1, 3), axis=0).max()) if len(co) else 1.0
    mod = obj.modifiers.new("PSE ghost outline", "NODES")
    mod.node_group = _outline_tree(0.002 * size)
    obj[names.MARK] = True
    obj["pse_part"] = part.name
    set_visible(part, show)
    return obj


def _outline_tree(radius):
    from .compat import new_socket
    tree = bpy.data.node_groups.new("PSE ghost outline", "GeometryNodeTree")
    tree[names.MARK] = True
    new_socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
    new_socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
    n, link = tree.nodes, tree.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    faces = n.new("GeometryNodeInputMeshEdgeNeighbors")
    boundary = n.new("FunctionNodeCompare")
    boundary.data_type, boundary.operation = "INT", "EQUAL"
    boundary.inputs[3].default_value = 1                     # B (int): edges of one face
    to_curve = n.new("GeometryNodeMeshToCurve")
    profile = n.new("GeometryNodeCurvePrimitiveCircle")
    profile.inputs["Resolution"].default_value = 6
    profile.inputs["Radius"].default_value = radius
    tube = n.new("GeometryNodeCurveToMesh")
    link(faces.outputs["Face Count"], boundary.inputs[2])    # A (int)
    link(gin.outputs[0], to_curve.inputs["Mesh"])
    link(boundary.outputs["Result"], to_curve.inputs["Selection"])
    link(to_curve.outputs["Curve"], tube.inputs["Curve"])
    link(profile.outputs["Curve"], tube.inputs["Profile Curve"])
    link(tube.outputs["Mesh"], gout.inputs[0])
    return tree


def find_ghost(part):
    obj = bpy.data.objects.get(names.ghost_name(part.name))
    return obj if obj is not None and obj.get("pse_part") == part.name and obj.get(names.MARK) else None


def set_visible(part, show: bool) -> None:
    obj = find_ghost(part)
    if obj is not None:
        obj.hide_viewport = obj.hide_render = not show


def remove_ghost(part) -> None:
    obj = find_ghost(part)
    if obj is None:
        return
    me = obj.data
    trees = [m.node_group for m in obj.modifiers if m.type == "NODES" and m.node_group is not None]
    bpy.data.objects.remove(obj)
    if me.users == 0:
        bpy.data.meshes.remove(me)
    for tree in trees:
        if tree.users == 0 and tree.get(names.MARK):
            bpy.data.node_groups.remove(tree)
