"""Mesh data between Blender and numpy: the nominal part, attributes, vertex groups.

Everything goes through ``foreach_get`` / ``foreach_set`` on flat arrays; no
Python loop runs over vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import bpy
import numpy as np

from ... import core
from .. import names
from ..units import mm_per_unit


@dataclass
class PartGeometry:
    """The nominal part as the engine sees it.

    Attributes
    ----------
    vertices : ndarray, shape (V, 3)
        Evaluated vertex positions in object space, mm.
    faces : ndarray of int, shape (F, k)
        Polygons when all have the same size, else the loop triangles.
    groups : dict of str -> bool ndarray (V,)
        Vertex groups (weight >= 0.5).
    mm_per_unit : float
    notes : list of str
    """

    vertices: np.ndarray
    faces: np.ndarray
    groups: dict
    mm_per_unit: float
    notes: list


def read_part(obj, depsgraph, scene) -> PartGeometry:
    """Read the part's evaluated mesh (its modifiers applied, no variant shown).

    Raises
    ------
    ValueError
        Not a mesh, or modifiers that change the vertex count (variants are
        shape keys of the base mesh, which need the same vertices).
    """
    if obj is None or obj.type != "MESH":
        raise ValueError("select a mesh object as the part"
                         + ("" if obj is None else f" ('{obj.name}' is a {obj.type.lower()})"))
    mm = mm_per_unit(scene)
    group_names = [g.name for g in obj.vertex_groups if not g.name.startswith(names.PREFIX)]
    notes = []
    with _nominal_view(obj), _group_reader(obj, group_names):
        depsgraph.update()
        ob_eval = obj.evaluated_get(depsgraph)
        me = ob_eval.to_mesh()
        try:
            n = len(me.vertices)
            if n != len(obj.data.vertices):
                mods = ", ".join(m.name for m in obj.modifiers if m.show_viewport) or "modifiers"
                raise ValueError(f"the part's modifiers ({mods}) change its vertex count from "
                                 f"{len(obj.data.vertices)} to {n}; apply them first, since variants are "
                                 "shape keys of the base mesh")
            co = np.empty(n * 3, dtype=np.float32)
            me.vertices.foreach_get("co", co)
            faces = faces_of(me)
            groups = {}
            for i, name in enumerate(group_names):
                attr = me.attributes.get(_group_attribute(i))
                if attr is not None:
                    w = np.empty(n, dtype=np.float32)
                    attr.data.foreach_get("value", w)
                    groups[name] = w >= 0.5
        finally:
            ob_eval.to_mesh_clear()
    if any(m.show_viewport and m.type not in _TOPOLOGY_ONLY and m.name != names.HEATMAP_MODIFIER
           for m in obj.modifiers):
        notes.append("the part has deforming modifiers: the study uses the evaluated shape, and variant "
                     "shape keys act before those modifiers")
    scale = tuple(obj.scale)
    if any(abs(c - 1.0) > 1e-6 for c in scale):
        notes.append(f"the object's scale ({', '.join(f'{c:g}' for c in scale)}) is not applied: the study is of "
                     "its mesh data, in its own axes and size (apply the scale, Ctrl A, to study it as shown)")
    vertices = own_coordinates(obj, co) * mm
    return PartGeometry(vertices, faces, groups, mm, notes)


def own_coordinates(obj, co32) -> np.ndarray:
    """A part's vertex coordinates (V, 3) float64 in its units: those of the deck or mesh file it was
    imported from where it still has them (:func:`deck_coordinates`, :func:`file_coordinates`), else
    Blender's float32 ones ``co32`` (V 3,)."""
    source = deck_coordinates(obj, co32)
    if source is None:
        source = file_coordinates(obj, co32)
    return co32.reshape(-1, 3).astype(float) if source is None else source


def file_coordinates(obj, co32) -> np.ndarray | None:
    """A part imported from an STL, OBJ or PLY file: its vertices' coordinates as the file writes them
    (float64), where every vertex is still where the file put it; else None."""
    path = obj.get(names.SOURCE_MESH)
    if not isinstance(path, str):
        return None
    try:
        xyz = core.geometry.mesh_files.read_coordinates(path)    # the check before import read it already
    except (OSError, ValueError, UnicodeDecodeError):
        return None
    return None if xyz is None else core.geometry.mesh_files.own_coordinates(co32.reshape(-1, 3), xyz)


def deck_coordinates(obj, co32) -> np.ndarray | None:
    """A part imported from a CAE deck: its nodes' coordinates (V, 3) as the deck writes them, in
    float64 and deck units, where the part still has them (each vertex's float32 coordinates are
    its node's, rounded); else None (no deck, the deck is gone or changed, or the part was edited).

    Blender holds coordinates in float32: at car-body positions (2000 mm) that rounds them by up to
    1e-4 mm, which a study, and every deck it exports, would otherwise carry."""
    path = obj.get(names.SOURCE_DECK)
    attr = obj.data.attributes.get(names.NODE_ID)
    if not isinstance(path, str) or attr is None or attr.data_type != "INT" or attr.domain != "POINT":
        return None
    try:
        table_ids, table_xyz = core.geometry.decks.node_table(path)
    except (OSError, ValueError, KeyError):
        return None
    ids = np.empty(len(attr.data), dtype=np.int32)
    attr.data.foreach_get("value", ids)
    order = np.argsort(table_ids, kind="stable")
    pos = np.searchsorted(table_ids[order], ids)
    if len(ids) * 3 != len(co32) or not len(order) or np.any(pos >= len(order)) \
            or np.any(table_ids[order][np.minimum(pos, len(order) - 1)] != ids):
        return None
    xyz = table_xyz[order][pos]
    if not np.array_equal(xyz.astype(np.float32).ravel(), co32):
        return None
    return xyz


def read_mesh_arrays(obj, mm_per_unit: float):
    """Vertices (mm, object space) and faces of a mesh object's own data (no modifiers)."""
    me = obj.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(float) * mm_per_unit, faces_of(me)


# Modifiers that keep vertex positions (the shape keys stay exact under them).
_TOPOLOGY_ONLY = {"TRIANGULATE", "WEIGHTED_NORMAL", "EDGE_SPLIT", "NODES"}


def faces_of(me) -> np.ndarray:
    n_poly = len(me.polygons)
    if n_poly == 0:
        return np.zeros((0, 3), dtype=np.int64)
    totals = np.empty(n_poly, dtype=np.int32)
    me.polygons.foreach_get("loop_total", totals)
    if np.all(totals == totals[0]) or (totals.min() >= 3 and totals.max() == 4):
        # One polygon size, or triangles and quads (CAE shells): kept as they are, -1 padding the triangles.
        loops = np.empty(len(me.loops), dtype=np.int32)
        me.loops.foreach_get("vertex_index", loops)
        starts = np.empty(n_poly, dtype=np.int32)
        me.polygons.foreach_get("loop_start", starts)
        k = int(totals.max())
        idx = starts[:, None] + np.arange(k)[None, :]
        out = loops[np.minimum(idx, len(loops) - 1)].astype(np.int64)
        out[np.arange(k)[None, :] >= totals[:, None]] = -1
        return out
    me.calc_loop_triangles()
    tris = np.empty(len(me.loop_triangles) * 3, dtype=np.int32)
    me.loop_triangles.foreach_get("vertices", tris)
    return tris.reshape(-1, 3).astype(np.int64)


def _group_attribute(i: int) -> str:
    return f"__pse_group_{i}"


class _nominal_view:
    """Show the basis shape (no variant) while the part is evaluated."""

    def __init__(self, obj):
        self.obj = obj

    def __enter__(self):
        o = self.obj
        self.saved = (o.show_only_shape_key, o.active_shape_key_index)
        if o.data.shape_keys is not None:
            o.active_shape_key_index = 0
            o.show_only_shape_key = True

    def __exit__(self, *exc):
        self.obj.show_only_shape_key, self.obj.active_shape_key_index = self.saved
        return False


class _group_reader:
    """A temporary Geometry Nodes modifier that copies vertex groups into float
    attributes of the evaluated mesh, so they can be read with foreach_get."""

    def __init__(self, obj, group_names):
        self.obj, self.group_names = obj, group_names

    def __enter__(self):
        self.mod = self.tree = None
        if not self.group_names:
            return
        tree = bpy.data.node_groups.new("__pse_group_reader", "GeometryNodeTree")
        from ..compat import new_socket
        new_socket(tree, "Geometry", "INPUT", "NodeSocketGeometry")
        new_socket(tree, "Geometry", "OUTPUT", "NodeSocketGeometry")
        gin = tree.nodes.new("NodeGroupInput")
        gout = tree.nodes.new("NodeGroupOutput")
        socket = gin.outputs[0]
        for i, name in enumerate(self.group_names):
            read = tree.nodes.new("GeometryNodeInputNamedAttribute")
            read.data_type = "FLOAT"
            read.inputs["Name"].default_value = name
            store = tree.nodes.new("GeometryNodeStoreNamedAttribute")
            store.data_type = "FLOAT"
            store.domain = "POINT"
            store.inputs["Name"].default_value = _group_attribute(i)
            tree.links.new(socket, store.inputs["Geometry"])
            tree.links.new(read.outputs["Attribute"], store.inputs["Value"])
            socket = store.outputs["Geometry"]
        tree.links.new(socket, gout.inputs[0])
        mod = self.obj.modifiers.new("__pse_group_reader", "NODES")
        mod.node_group = tree
        self.mod, self.tree = mod, tree

    def __exit__(self, *exc):
        if self.mod is not None:
            self.obj.modifiers.remove(self.mod)
            bpy.data.node_groups.remove(self.tree)
        return False


def new_mesh(name, vertices, faces):
    """A mesh datablock from vertices (scene units) and faces: an (F, k) array or a list of them."""
    V = np.asarray(vertices, dtype=float)
    blocks = [np.asarray(faces, dtype=np.int64)] if isinstance(faces, np.ndarray) else \
        [np.asarray(f, dtype=np.int64) for f in faces]          # one (F, k) array per polygon size
    if len(blocks) == 1 and blocks[0].ndim == 2 and np.any(blocks[0] < 0):   # -1 padding of mixed sizes
        arr = blocks[0]
        size = np.sum(arr >= 0, axis=1)
        blocks = [arr[size == k][:, :k] for k in np.unique(size)]
    loops = np.concatenate([b.ravel() for b in blocks])
    sizes = np.concatenate([np.full(len(b), b.shape[1]) for b in blocks])
    me = bpy.data.meshes.new(name)
    me.vertices.add(len(V))
    me.vertices.foreach_set("co", V.astype(np.float32).ravel())
    me.loops.add(len(loops))
    me.loops.foreach_set("vertex_index", loops.astype(np.int32))
    me.polygons.add(len(sizes))
    if len(sizes):                               # a point cloud (a scan) has no faces
        me.polygons.foreach_set("loop_start", np.r_[0, np.cumsum(sizes)[:-1]].astype(np.int32))
    me.update()
    me.validate()
    return me


def create_part_object(name, vertices_mm, faces, scene, groups=None, collection=None):
    """A new mesh object from arrays (mm -> scene units), with vertex groups.

    Parameters
    ----------
    vertices_mm : ndarray (V, 3)
    faces : ndarray (F, k) of int, or a list of such arrays (mixed polygon sizes)
    groups : dict of str -> bool mask (V,), optional
    """
    me = new_mesh(name, np.asarray(vertices_mm, dtype=float) / mm_per_unit(scene), faces)
    obj = bpy.data.objects.new(name, me)
    (collection or scene.collection).objects.link(obj)
    for gname, mask in (groups or {}).items():
        vg = obj.vertex_groups.new(name=gname)
        idx = np.flatnonzero(mask)
        if len(idx):
            vg.add(idx.tolist(), 1.0, "REPLACE")
    return obj


def collection_of(obj):
    """The collection new helper objects of ``obj`` go into (its own, else the scene's)."""
    return obj.users_collection[0] if obj.users_collection else bpy.context.scene.collection


def show_color_attribute(mesh, name) -> bool:
    """Make the colour attribute ``name`` the active and the rendered one (False if it is missing)."""
    names_list = [a.name for a in mesh.color_attributes]
    if name not in names_list:
        return False
    mesh.color_attributes.active_color_name = name
    mesh.color_attributes.render_color_index = names_list.index(name)
    return True


def set_float_attribute(mesh, name, values, domain="POINT"):
    """Create or replace a float attribute with ``values`` (V,)."""
    attr = mesh.attributes.get(name)
    if attr is not None and (attr.data_type != "FLOAT" or attr.domain != domain):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(name, "FLOAT", domain)
    attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.float32))
    return attr


def set_color_attribute(mesh, name, rgba):
    """Create or replace a FLOAT_COLOR point attribute with ``rgba`` (V, 4)."""
    attr = mesh.color_attributes.get(name)
    if attr is not None and (attr.data_type != "FLOAT_COLOR" or attr.domain != "POINT"):
        mesh.color_attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.color_attributes.new(name, "FLOAT_COLOR", "POINT")
    attr.data.foreach_set("color", np.ascontiguousarray(rgba, dtype=np.float32).ravel())
    return attr


def get_float_attribute(mesh, name):
    attr = mesh.attributes.get(name)
    if attr is None:
        return None
    out = np.empty(len(attr.data), dtype=np.float32)
    attr.data.foreach_get("value", out)
    return out


def remove_pse_attributes(mesh) -> None:
    """Remove every attribute the extension made."""
    for name in [a.name for a in mesh.attributes if a.name.startswith(names.PREFIX)]:
        attr = mesh.attributes.get(name)
        if attr is not None:
            mesh.attributes.remove(attr)


def write_influence_groups(obj, W, counts, levels=1000) -> int:
    """One vertex group per control point holding its weights W[:, J] (eq. 8).

    Weights are written in ``levels`` steps (one ``add`` call per distinct
    value, never per vertex); weights below half a step are left out.

    Returns the number of groups written.
    """
    remove_influence_groups(obj)
    import scipy.sparse as sp

    Wd = W.toarray() if sp.issparse(W) else np.asarray(W)
    q = np.round(Wd * levels).astype(np.int32)
    g = Wd.shape[1]
    for J in range(g):
        i, j, k = np.unravel_index(J, counts)
        vg = obj.vertex_groups.new(name=names.INFLUENCE_GROUP.format(i, j, k))
        col = q[:, J]
        nz = np.flatnonzero(col)
        if not len(nz):
            continue
        order = nz[np.argsort(col[nz], kind="stable")]
        vals, starts = np.unique(col[order], return_index=True)
        bounds = np.r_[starts, len(order)]
        for v, a, b in zip(vals, bounds[:-1], bounds[1:]):
            vg.add(order[a:b].tolist(), float(v) / levels, "REPLACE")
    return g


def remove_influence_groups(obj) -> None:
    for vg in [vg for vg in obj.vertex_groups if vg.name.startswith(names.INFLUENCE_GROUP.split("{")[0])]:
        obj.vertex_groups.remove(vg)
