"""The control net as renderable geometry (paper Figs. 6 and 8): a lattice object never renders, so
the net is a mesh of its points and grid edges that Geometry Nodes turns into thin tubes with a small
ball at every point.

Two objects per part, parented to it: the nominal net (grey) and the displaced net, which follows
the frame — frame f shows the control points of variant f, moved by F x dP (the display
exaggeration, like the part) — from per-variant point attributes ``PSE_dP_<f>``, with no Python
handler, so a plain Blender renders both. Hidden in renders unless asked for (``--show-envelope``).
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from .. import names
from ..compat import enable_nodes, new_socket
from .mesh import collection_of, set_color_attribute

NOMINAL_COLOR = (0.35, 0.35, 0.38, 1.0)
VARIANT_COLOR = (0.95, 0.45, 0.05, 1.0)
EXAGGERATION, RADIUS, INK = "Exaggeration", "Radius", "Colour"


def net_name(part_name: str, displaced: bool) -> str:
    return f"{part_name}_PSE_net" + ("" if displaced else "_nominal")


def grid_edges(counts) -> np.ndarray:
    """Edges (E, 2) of the control grid, engine index ``J = (i*(m+1) + j)*(n+1) + k``."""
    nu, nv, nw = counts
    J = np.arange(nu * nv * nw).reshape(nu, nv, nw)
    return np.vstack([np.column_stack([J[:-1].ravel(), J[1:].ravel()]),
                      np.column_stack([J[:, :-1].ravel(), J[:, 1:].ravel()]),
                      np.column_stack([J[:, :, :-1].ravel(), J[:, :, 1:].ravel()])])


def write_nets(part, env, displacements_mm, mm_per_unit, exaggeration=1.0, show=False):
    """Create (or replace) the nominal and displaced nets of ``part``.

    Parameters
    ----------
    env : core.Envelope
    displacements_mm : ndarray (K, g, 3) or None
        The kept variants' control-point moves (frame f shows variant f).
    exaggeration : float
        Display scale of the moves (the part's).
    show : bool
        Visible in renders.
    """
    remove_nets(part)
    P = env.control_points() / mm_per_unit
    size = float(np.ptp(P, axis=0).max()) or 1.0
    tree = _tree()
    made = []
    for displaced in (False, True):
        name = net_name(part.name, displaced)
        me = bpy.data.meshes.new(name)
        me.from_pydata(P.tolist(), grid_edges(env.counts).tolist(), [])
        set_color_attribute(me, names.NET_COLOR, np.tile(NOMINAL_COLOR, (len(P), 1)))
        me.color_attributes.active_color_name = names.NET_COLOR
        if displaced and displacements_mm is not None:
            for q, dP in enumerate(np.asarray(displacements_mm)):
                attr = me.attributes.new(names.NET_DP_ATTRIBUTE.format(q + 1), "FLOAT_VECTOR", "POINT")
                attr.data.foreach_set("vector", (dP / mm_per_unit).astype(np.float32).ravel())
        obj = bpy.data.objects.new(name, me)
        collection_of(part).objects.link(obj)
        obj.parent = part
        obj.matrix_parent_inverse = Matrix.Identity(4)
        obj.hide_select = True
        obj[names.MARK] = True
        obj[names.PART] = part.name
        mod = obj.modifiers.new("PSE net", "NODES")
        mod.node_group = tree
        items = tree.interface.items_tree
        mod[items[EXAGGERATION].identifier] = float(exaggeration) if displaced else 0.0
        mod[items[RADIUS].identifier] = (0.0022 if displaced else 0.0015) * size
        mod[items[INK].identifier] = VARIANT_COLOR if displaced else NOMINAL_COLOR
        made.append(obj)
    set_visible(part, show)
    return made


def _tree():
    tree = bpy.data.node_groups.get("PSE net")
    if tree is not None and tree.get(names.MARK):
        return tree
    tree = bpy.data.node_groups.new("PSE net", "GeometryNodeTree")
    tree[names.MARK] = True
    new_socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
    new_socket(tree, EXAGGERATION, "INPUT", "NodeSocketFloat")
    new_socket(tree, RADIUS, "INPUT", "NodeSocketFloat")
    new_socket(tree, INK, "INPUT", "NodeSocketColor")
    new_socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
    n, link = tree.nodes, tree.links.new
    gin, gout = n.new("NodeGroupInput"), n.new("NodeGroupOutput")
    move = _moved_points(tree, gin)
    tube, real = _tubes_and_balls(tree, gin, move)
    join = n.new("GeometryNodeJoinGeometry")
    # Join takes its links in reverse order: the net's own mesh (points and edges, which do not
    # render) comes first, and with it its colour attribute as the active one.
    for s in (real.outputs["Geometry"], tube.outputs["Mesh"], move.outputs["Geometry"]):
        link(s, join.inputs["Geometry"])
    ink = n.new("GeometryNodeStoreNamedAttribute")
    ink.data_type = "FLOAT_COLOR"
    ink.domain = "POINT"
    ink.inputs["Name"].default_value = names.NET_COLOR
    link(join.outputs["Geometry"], ink.inputs["Geometry"])
    link(gin.outputs[INK], next(s for s in ink.inputs if s.name == "Value" and s.enabled))
    material = n.new("GeometryNodeSetMaterial")
    material.inputs["Material"].default_value = _material()
    link(ink.outputs["Geometry"], material.inputs["Geometry"])
    link(material.outputs["Geometry"], gout.inputs[0])
    return tree



def _moved_points(tree, gin):
    """Frame f: the points move by F x PSE_dP_<f> (a missing attribute reads as zero: the nominal
    net). Returns the Set Position node."""
    n, link = tree.nodes, tree.links.new
    time = n.new("GeometryNodeInputSceneTime")
    number = n.new("FunctionNodeValueToString")
    number.inputs["Decimals"].default_value = 0
    prefix = n.new("FunctionNodeInputString")
    prefix.string = names.NET_DP_ATTRIBUTE.format("")
    join_name = n.new("GeometryNodeStringJoin")
    read = n.new("GeometryNodeInputNamedAttribute")
    read.data_type = "FLOAT_VECTOR"
    scale = n.new("ShaderNodeVectorMath")
    scale.operation = "SCALE"
    move = n.new("GeometryNodeSetPosition")
    link(time.outputs["Frame"], number.inputs["Value"])
    link(number.outputs["String"], join_name.inputs["Strings"])      # reverse link order: number first
    link(prefix.outputs["String"], join_name.inputs["Strings"])
    link(join_name.outputs["String"], read.inputs["Name"])
    link(read.outputs["Attribute"], scale.inputs[0])
    link(gin.outputs[EXAGGERATION], scale.inputs["Scale"])
    link(gin.outputs[0], move.inputs["Geometry"])
    link(scale.outputs["Vector"], move.inputs["Offset"])
    return move


def _tubes_and_balls(tree, gin, move):
    """Tubes along the edges, a ball at each point: the Curve to Mesh and Realize Instances nodes."""
    n, link = tree.nodes, tree.links.new
    to_curve = n.new("GeometryNodeMeshToCurve")
    profile = n.new("GeometryNodeCurvePrimitiveCircle")
    profile.inputs["Resolution"].default_value = 8
    tube = n.new("GeometryNodeCurveToMesh")
    link(move.outputs["Geometry"], to_curve.inputs["Mesh"])
    link(gin.outputs[RADIUS], profile.inputs["Radius"])
    link(to_curve.outputs["Curve"], tube.inputs["Curve"])
    link(profile.outputs["Curve"], tube.inputs["Profile Curve"])
    ball = n.new("GeometryNodeMeshUVSphere")
    ball.inputs["Segments"].default_value = 12
    ball.inputs["Rings"].default_value = 6
    ball_radius = n.new("ShaderNodeMath")
    ball_radius.operation = "MULTIPLY"
    ball_radius.inputs[1].default_value = 2.6
    link(gin.outputs[RADIUS], ball_radius.inputs[0])
    link(ball_radius.outputs["Value"], ball.inputs["Radius"])
    points = n.new("GeometryNodeMeshToPoints")
    link(move.outputs["Geometry"], points.inputs["Mesh"])
    on_points = n.new("GeometryNodeInstanceOnPoints")
    link(points.outputs["Points"], on_points.inputs["Points"])
    link(ball.outputs["Mesh"], on_points.inputs["Instance"])
    real = n.new("GeometryNodeRealizeInstances")
    link(on_points.outputs["Instances"], real.inputs["Geometry"])
    return tube, real


def _material():
    """The net's colour in Cycles (Workbench shows the colour attribute)."""
    mat = bpy.data.materials.get("PSE net")
    if mat is not None and mat.get(names.MARK):
        return mat
    mat = bpy.data.materials.new("PSE net")
    mat[names.MARK] = True
    enable_nodes(mat)
    nt = mat.node_tree
    bsdf = next(x for x in nt.nodes if x.type == "BSDF_PRINCIPLED")
    attr = nt.nodes.new("ShaderNodeAttribute")
    attr.attribute_name = names.NET_COLOR
    nt.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def find_nets(part) -> list:
    out = []
    for displaced in (False, True):
        obj = bpy.data.objects.get(net_name(part.name, displaced))
        if obj is not None and obj.get(names.MARK) and obj.get(names.PART) == part.name:
            out.append(obj)
    return out


def set_visible(part, show: bool, which=(False, True)) -> None:
    """Show the nets in renders and viewports (``which``: False the nominal net, True the displaced)."""
    for obj in find_nets(part):
        displaced = obj.name == net_name(part.name, True)
        obj.hide_render = obj.hide_viewport = not (show and displaced in which)


def set_exaggeration(part, factor: float) -> None:
    for obj in find_nets(part):
        if obj.name == net_name(part.name, True):
            mod = obj.modifiers.get("PSE net")
            mod[mod.node_group.interface.items_tree[EXAGGERATION].identifier] = float(factor)
            obj.update_tag()


def remove_nets(part) -> None:
    for obj in find_nets(part):
        me = obj.data
        bpy.data.objects.remove(obj)
        if me.users == 0:
            bpy.data.meshes.remove(me)
    tree = bpy.data.node_groups.get("PSE net")
    if tree is not None and tree.users == 0 and tree.get(names.MARK):
        bpy.data.node_groups.remove(tree)
