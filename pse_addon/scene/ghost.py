"""The nominal ghost: the outline of the part's nominal shape (its basis: the boundary edges, i.e. the
part's edge and its holes), parented to it, so an exaggerated variant is seen against the nominal.
Shown in the turntable; a panel toggle."""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from .. import names
from .mesh import collection_of


def boundary_edges(me) -> np.ndarray:
    """Edges (E, 2) of ``me`` used by exactly one face: the part's outline and its holes."""
    # int32, Blender's own index type: foreach_get then copies without a conversion buffer (at a
    # million vertices the int64 arrays and their buffers were 0.2 GB).
    edge_of_loop = np.empty(len(me.loops), dtype=np.int32)
    me.loops.foreach_get("edge_index", edge_of_loop)
    once = np.bincount(edge_of_loop, minlength=len(me.edges)) == 1
    del edge_of_loop
    ends = np.empty(len(me.edges) * 2, dtype=np.int32)
    me.edges.foreach_get("vertices", ends)
    return ends.reshape(-1, 2)[once].astype(np.int64)


def write_ghost(part, show: bool = True):
    """Create (or refresh) the ghost of ``part``: the outline of its basis shape, no modifiers."""
    remove_ghost(part)
    me = part.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    key = me.shape_keys
    (key.reference_key.points if key is not None else me.vertices).foreach_get("co", co)
    co = co.reshape(-1, 3)
    # Only the outline (boundary edges and their vertices) is kept: renders ignore display_type, so
    # Geometry Nodes turns the edges into thin tubes, which a plain Blender renders too.
    edges = boundary_edges(me)
    used, local = np.unique(edges, return_inverse=True)
    ghost_mesh = bpy.data.meshes.new(names.ghost_name(part.name))
    ghost_mesh.from_pydata(co[used].tolist(), local.reshape(-1, 2).tolist(), [])
    obj = bpy.data.objects.new(names.ghost_name(part.name), ghost_mesh)
    collection_of(part).objects.link(obj)
    obj.parent = part
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.hide_select = True
    size = float(np.ptp(co, axis=0).max()) if len(co) else 1.0
    mod = obj.modifiers.new("PSE ghost outline", "NODES")
    mod.node_group = _outline_tree(0.002 * size)
    obj[names.MARK] = True
    obj[names.PART] = part.name
    set_visible(part, show)
    return obj


def _outline_tree(radius):
    from ..compat import new_socket
    tree = bpy.data.node_groups.new("PSE ghost outline", "GeometryNodeTree")
    tree[names.MARK] = True
    new_socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
    new_socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
    n, link = tree.nodes, tree.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    to_curve = n.new("GeometryNodeMeshToCurve")
    profile = n.new("GeometryNodeCurvePrimitiveCircle")
    profile.inputs["Resolution"].default_value = 6
    profile.inputs["Radius"].default_value = radius
    tube = n.new("GeometryNodeCurveToMesh")
    link(gin.outputs[0], to_curve.inputs["Mesh"])
    link(to_curve.outputs["Curve"], tube.inputs["Curve"])
    link(profile.outputs["Curve"], tube.inputs["Profile Curve"])
    link(tube.outputs["Mesh"], gout.inputs[0])
    return tree


def find_ghost(part):
    obj = bpy.data.objects.get(names.ghost_name(part.name))
    return obj if obj is not None and obj.get(names.PART) == part.name and obj.get(names.MARK) else None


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
