"""Heat maps: static colour attributes (risk, std) and the deviation of the
variant on screen, which follows the playhead with no Python handler.

With the nominal reference, a Geometry Nodes modifier computes the deviation of
the shape on screen from the stored nominal positions and normals —
(position - nominal) . normal, over the upper or lower limit — and colours it
(Color Ramp -> Store Named Attribute into ``PSE_deviation``): three attributes
whatever the number of variants. With another reference (best fit, locators,
the restrained state) the deviation of a variant is not a function of its shape
alone, so per-variant float attributes ``PSE_dev_<f>`` hold deviation / limit
and the modifier picks the frame's — Scene Time -> Value to String -> Join
Strings -> Named Attribute. Either way the saved file plays and renders its
heat map in a Blender without the extension (a render farm).
"""

from __future__ import annotations

import bpy
import numpy as np

from .. import names
from ..compat import new_socket
from . import colormaps
from .mesh import remove_pse_attributes, set_color_attribute, set_float_attribute, show_color_attribute

HEATMAPS = ("DEVIATION", "RISK", "STD", "NONE")
EXAGGERATION = "Exaggeration"
_ATTRIBUTE = {"DEVIATION": names.DEVIATION, "RISK": names.RISK, "STD": names.STD, "RISK_FREE": names.RISK + "_free"}


def deviation_ratio(d, lower, upper, required) -> np.ndarray:
    """Signed deviation over its limit: d / upper above, d / |lower| below; 0 where not required."""
    d = np.asarray(d, dtype=float)
    up = np.where(required, upper, 1.0)[:, None] if d.ndim == 2 else np.where(required, upper, 1.0)
    lo = np.where(required, -lower, 1.0)[:, None] if d.ndim == 2 else np.where(required, -lower, 1.0)
    ratio = np.where(d >= 0, d / up, d / lo)
    mask = required[:, None] if d.ndim == 2 else required
    return np.where(mask, ratio, 0.0)


def write_heatmaps(part, ratios, exceed_prob, dev_std, t, stats, free_ratios=None, free_exceed=None,
                   exaggerate: float = 1.0, computed=None) -> None:
    """Write all heat-map data of a study onto the part's mesh.

    Parameters
    ----------
    ratios : ndarray (V, K)
        Deviation / limit of each kept variant.
    exceed_prob, dev_std, t : ndarray (V,)
    stats : dict of str -> ndarray (V,)
        Per-vertex statistics stored as float attributes.
    free_ratios, free_exceed : ndarray (V, K), (V,), optional
        The free state beside a restrained study (``PSE_devfree_<f>``, ``PSE_risk_free``).
    computed : dict, optional
        With the nominal reference: ``normals`` (V, 3), ``lower``, ``upper`` (V,) mm, ``required``
        (V,) and ``mm_per_unit``; the modifier then computes the deviation from the shape on screen
        and no per-variant attribute is stored.
    """
    me = part.data
    remove_heatmaps(part)
    K = ratios.shape[1]
    if computed is not None and free_ratios is None:
        _store_reference_frame(me, computed)
    else:
        computed = None
        for q in range(K):
            set_float_attribute(me, names.DEV_ATTRIBUTE.format(q + 1), ratios[:, q])
            if free_ratios is not None:
                set_float_attribute(me, names.DEV_FREE_ATTRIBUTE.format(q + 1), free_ratios[:, q])
    if free_exceed is not None:
        f = np.nan_to_num(free_exceed, nan=0.0)
        set_color_attribute(me, names.RISK + "_free", colormaps.apply(colormaps.SEQUENTIAL, f / max(float(f.max()), 1e-12)))
    for name, values in stats.items():
        set_float_attribute(me, name, np.nan_to_num(values, nan=0.0))
    risk = np.nan_to_num(exceed_prob, nan=0.0)
    peak = max(float(risk.max()), 1e-12)
    set_color_attribute(me, names.RISK, colormaps.apply(colormaps.SEQUENTIAL, risk / peak))
    rel = np.where(np.isfinite(t), dev_std / np.where(np.isfinite(t), t, 1.0), 0.0)
    set_color_attribute(me, names.STD, colormaps.apply(colormaps.SEQUENTIAL, rel / max(float(rel.max()), 1e-12)))
    # Placeholder the modifier overwrites on evaluation; its stored value is variant 1.
    set_color_attribute(me, names.DEVIATION, colormaps.deviation_colors(ratios[:, 0] if K else np.zeros(len(t))))
    _store_nominal(me)
    _add_modifier(part, computed is not None)
    set_exaggeration(part, exaggerate)
    show(part, "DEVIATION")


def _store_nominal(me) -> None:
    """The nominal positions (the basis shape) as a point attribute, for the display exaggeration."""
    key = me.shape_keys
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    (key.reference_key.data if key is not None else me.vertices).foreach_get("co", co)
    attr = me.attributes.get(names.NOMINAL)
    if attr is not None:
        me.attributes.remove(attr)
    me.attributes.new(names.NOMINAL, "FLOAT_VECTOR", "POINT").data.foreach_set("vector", co)


def _store_reference_frame(me, computed) -> None:
    """Nominal normals and the reciprocal limits in scene units (0 where not required)."""
    mm = float(computed["mm_per_unit"])
    req = np.asarray(computed["required"], dtype=bool)
    inv_up = np.where(req, mm / np.where(req, computed["upper"], 1.0), 0.0)
    inv_lo = np.where(req, mm / np.where(req, -np.asarray(computed["lower"]), 1.0), 0.0)
    attr = me.attributes.get(names.NORMAL)
    if attr is not None:
        me.attributes.remove(attr)
    me.attributes.new(names.NORMAL, "FLOAT_VECTOR", "POINT").data.foreach_set(
        "vector", np.ascontiguousarray(computed["normals"], dtype=np.float32).ravel())
    set_float_attribute(me, names.INV_UPPER, inv_up)
    set_float_attribute(me, names.INV_LOWER, inv_lo)


def show(part, which: str) -> None:
    """Make one heat map the active (and rendered) colour attribute."""
    if which != "NONE" and which in _ATTRIBUTE:
        show_color_attribute(part.data, _ATTRIBUTE[which])


def set_state(part, state: str) -> None:
    """Deviations of the restrained (``"RESTRAINED"``) or the free (``"FREE"``) shapes in the frame heat map."""
    tree = bpy.data.node_groups.get(names.heatmap_group_name(part.name))
    if tree is None or "PSE prefix" not in tree.nodes:
        return
    fmt = names.DEV_ATTRIBUTE if state == "RESTRAINED" else names.DEV_FREE_ATTRIBUTE
    if state == "FREE" and names.DEV_FREE_ATTRIBUTE.format(1) not in part.data.attributes:
        fmt = names.DEV_ATTRIBUTE
    tree.nodes["PSE prefix"].string = fmt.format("")


def remove_heatmaps(part) -> None:
    mod = part.modifiers.get(names.HEATMAP_MODIFIER)
    if mod is not None and mod.type == "NODES" and mod.node_group is not None and mod.node_group.get(names.MARK):
        part.modifiers.remove(mod)
    tree = bpy.data.node_groups.get(names.heatmap_group_name(part.name))
    if tree is not None and tree.users == 0 and tree.get(names.MARK):
        bpy.data.node_groups.remove(tree)
    remove_pse_attributes(part.data)


def _add_modifier(part, computed: bool) -> None:
    tree = bpy.data.node_groups.get(names.heatmap_group_name(part.name))
    if tree is not None and tree.get(names.MARK) and tree.users == 0:
        bpy.data.node_groups.remove(tree)
    tree = _build_tree(names.heatmap_group_name(part.name), computed)
    mod = part.modifiers.new(names.HEATMAP_MODIFIER, "NODES")
    mod.node_group = tree


def _computed_ratio(tree):
    """Deviation / limit of the shape on screen: (position - nominal) . normal times the reciprocal
    upper limit where it is positive, the reciprocal lower limit where it is negative."""
    nodes, links = tree.nodes, tree.links

    def named(attr, kind):
        node = nodes.new("GeometryNodeInputNamedAttribute")
        node.data_type = kind
        node.inputs["Name"].default_value = attr
        return node.outputs["Attribute"]

    position = nodes.new("GeometryNodeInputPosition")
    delta = nodes.new("ShaderNodeVectorMath")
    delta.operation = "SUBTRACT"
    links.new(position.outputs["Position"], delta.inputs[0])
    links.new(named(names.NOMINAL, "FLOAT_VECTOR"), delta.inputs[1])
    dot = nodes.new("ShaderNodeVectorMath")
    dot.operation = "DOT_PRODUCT"
    links.new(delta.outputs["Vector"], dot.inputs[0])
    links.new(named(names.NORMAL, "FLOAT_VECTOR"), dot.inputs[1])
    d = dot.outputs["Value"]
    positive = nodes.new("ShaderNodeMath")
    positive.operation = "GREATER_THAN"
    positive.inputs[1].default_value = 0.0
    links.new(d, positive.inputs[0])
    inv = nodes.new("ShaderNodeMix")                  # factor 1 (d > 0): 1 / upper, else 1 / |lower|
    inv.data_type = "FLOAT"
    links.new(positive.outputs["Value"], inv.inputs["Factor"])
    links.new(named(names.INV_LOWER, "FLOAT"), next(s for s in inv.inputs if s.name == "A" and s.enabled))
    links.new(named(names.INV_UPPER, "FLOAT"), next(s for s in inv.inputs if s.name == "B" and s.enabled))
    ratio = nodes.new("ShaderNodeMath")
    ratio.operation = "MULTIPLY"
    links.new(d, ratio.inputs[0])
    links.new(next(s for s in inv.outputs if s.name == "Result" and s.enabled), ratio.inputs[1])
    return ratio.outputs["Value"]


def _build_tree(name, computed: bool = False):
    tree = bpy.data.node_groups.new(name, "GeometryNodeTree")
    tree[names.MARK] = True
    new_socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
    factor = new_socket(tree, EXAGGERATION, "INPUT", "NodeSocketFloat")
    factor.default_value, factor.min_value = 1.0, 0.0
    new_socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
    nodes, links = tree.nodes, tree.links
    gin = nodes.new("NodeGroupInput")
    gout = nodes.new("NodeGroupOutput")
    time = nodes.new("GeometryNodeInputSceneTime")
    to_str = nodes.new("FunctionNodeValueToString")
    to_str.inputs["Decimals"].default_value = 0
    prefix = nodes.new("FunctionNodeInputString")
    prefix.name = "PSE prefix"
    prefix.string = names.DEV_ATTRIBUTE.format("")
    join = nodes.new("GeometryNodeStringJoin")
    join.inputs["Delimiter"].default_value = ""
    read = nodes.new("GeometryNodeInputNamedAttribute")
    read.data_type = "FLOAT"
    to_unit = nodes.new("ShaderNodeMath")            # [-1, 1] -> [0, 1]
    to_unit.operation = "MULTIPLY_ADD"
    to_unit.inputs[1].default_value = 0.5
    to_unit.inputs[2].default_value = 0.5
    ramp = nodes.new("ShaderNodeValToRGB")
    _set_ramp(ramp.color_ramp, colormaps.DIVERGING)
    store = nodes.new("GeometryNodeStoreNamedAttribute")
    store.data_type = "FLOAT_COLOR"
    store.domain = "POINT"
    store.inputs["Name"].default_value = names.DEVIATION
    if computed:
        for node in (time, to_str, prefix, join, read):
            nodes.remove(node)
        links.new(_computed_ratio(tree), to_unit.inputs[0])
    else:
        links.new(time.outputs["Frame"], to_str.inputs["Value"])
        # Join Strings takes its linked strings in reverse link order: link the number first.
        links.new(to_str.outputs["String"], join.inputs["Strings"])
        links.new(prefix.outputs["String"], join.inputs["Strings"])
        links.new(join.outputs["String"], read.inputs["Name"])
        links.new(read.outputs["Attribute"], to_unit.inputs[0])
    links.new(to_unit.outputs["Value"], ramp.inputs["Fac"])
    move = _exaggeration_nodes(tree, gin)
    links.new(gin.outputs[0], store.inputs["Geometry"])
    links.new(ramp.outputs["Color"], store.inputs["Value"])
    links.new(store.outputs["Geometry"], move.inputs["Geometry"])
    links.new(move.outputs["Geometry"], gout.inputs[0])
    return tree


def _exaggeration_nodes(tree, gin):
    """Display exaggeration: position + (F - 1) (position - nominal), so the shown shape is
    nominal + F (variant - nominal); the shape keys, and everything computed, stay true. Returns the
    Set Position node (its geometry input is left to link)."""
    nodes, links = tree.nodes, tree.links
    position = nodes.new("GeometryNodeInputPosition")
    nominal = nodes.new("GeometryNodeInputNamedAttribute")
    nominal.data_type = "FLOAT_VECTOR"
    nominal.inputs["Name"].default_value = names.NOMINAL
    delta = nodes.new("ShaderNodeVectorMath")
    delta.operation = "SUBTRACT"
    minus_one = nodes.new("ShaderNodeMath")
    minus_one.operation = "SUBTRACT"
    minus_one.inputs[1].default_value = 1.0
    offset = nodes.new("ShaderNodeVectorMath")
    offset.operation = "SCALE"
    move = nodes.new("GeometryNodeSetPosition")
    links.new(position.outputs["Position"], delta.inputs[0])
    links.new(nominal.outputs["Attribute"], delta.inputs[1])
    links.new(gin.outputs[EXAGGERATION], minus_one.inputs[0])
    links.new(delta.outputs["Vector"], offset.inputs[0])
    links.new(minus_one.outputs["Value"], offset.inputs["Scale"])
    links.new(offset.outputs["Vector"], move.inputs["Offset"])
    return move


def set_exaggeration(part, factor: float) -> None:
    """The display scale F of the variation (display only: nominal + F (shown - nominal))."""
    mod = part.modifiers.get(names.HEATMAP_MODIFIER)
    if mod is None or mod.node_group is None or not mod.node_group.get(names.MARK):
        return
    item = mod.node_group.interface.items_tree.get(EXAGGERATION)
    if item is not None:
        mod[item.identifier] = float(factor)
        part.update_tag()


def exaggeration(part) -> float:
    mod = part.modifiers.get(names.HEATMAP_MODIFIER)
    if mod is None or mod.node_group is None:
        return 1.0
    item = mod.node_group.interface.items_tree.get(EXAGGERATION)
    return float(mod[item.identifier]) if item is not None and item.identifier in mod else 1.0


def _set_ramp(ramp, stops) -> None:
    ramp.interpolation = "LINEAR"
    ramp.color_mode = "RGB"
    els = ramp.elements          # starts with two elements, at 0 and 1
    els[0].position, els[-1].position = stops[0][0], stops[-1][0]
    for pos, _ in stops[1:-1]:
        els.new(pos)             # kept sorted by position
    for el, (_, col) in zip(els, stops):
        el.color = col
