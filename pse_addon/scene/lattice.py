"""The envelope as a Lattice object parented to the part.

The lattice only *shows* the control net (its display interpolation is
KEY_LINEAR); the deformation is computed by the engine and written to shape
keys. Blender orders lattice points u fastest; the engine's flat index is
``J = (i*(m+1) + j)*(n+1) + k``; the conversion lives here only.
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from .. import names
from .mesh import collection_of


def blender_order(counts) -> np.ndarray:
    """For each lattice point (u fastest), the engine index J, shape (g,)."""
    nu, nv, nw = counts
    k, j, i = np.meshgrid(np.arange(nw), np.arange(nv), np.arange(nu), indexing="ij")
    return ((i * nv + j) * nw + k).ravel()


def frame_matrix(env, mm_per_unit) -> Matrix:
    """Matrix mapping lattice space [-0.5, 0.5]^3 onto the envelope frame (scene units)."""
    R = env.axes.T                      # columns u, v, w
    S = np.diag(env.size / mm_per_unit)
    centre = (env.origin + env.axes.T @ (0.5 * env.size)) / mm_per_unit
    M = np.eye(4)
    M[:3, :3] = R @ S
    M[:3, 3] = centre
    return Matrix(M.tolist())


def local_points(env, displacements=None) -> np.ndarray:
    """Control points in lattice space, engine order, shape (g, 3)."""
    local = env.parameters() - 0.5
    if displacements is not None:
        local = local + (np.asarray(displacements) @ env.axes.T) / env.size
    return local


def ensure_lattice(part, env, mm_per_unit, collection=None):
    """Create (or rebuild) the envelope lattice of ``part``."""
    name = names.lattice_name(part.name)
    remove_lattice(part)
    lat = bpy.data.lattices.new(name)
    obj = bpy.data.objects.new(name, lat)
    (collection or collection_of(part)).objects.link(obj)
    # Point counts must be set once the object exists (and before any shape key).
    lat.points_u, lat.points_v, lat.points_w = env.counts
    lat.interpolation_type_u = lat.interpolation_type_v = lat.interpolation_type_w = "KEY_LINEAR"
    lat.use_outside = False
    obj.parent = part
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.matrix_basis = frame_matrix(env, mm_per_unit)
    obj.display_type = "WIRE"
    obj.hide_render = True
    pts = local_points(env)[blender_order(env.counts)]
    lat.points.foreach_set("co_deform", pts.astype(np.float32).ravel())
    obj[names.PART] = part.name
    return obj


def find_lattice(part):
    """The envelope lattice this extension made for ``part`` (None if there is none)."""
    obj = bpy.data.objects.get(names.lattice_name(part.name))
    ok = obj is not None and obj.type == "LATTICE" and obj.get(names.PART) == part.name
    return obj if ok else None


def remove_lattice(part) -> None:
    obj = find_lattice(part)
    if obj is None:
        return
    lat = obj.data
    key = lat.shape_keys
    ad = key.animation_data if key is not None else None
    actions = [s.action for t in (ad.nla_tracks if ad else []) for s in t.strips
               if s.action is not None and s.action.get(names.MARK)]
    bpy.data.objects.remove(obj)
    if lat.users == 0:
        bpy.data.lattices.remove(lat)
    for action in actions:
        if action.users == 0:
            bpy.data.actions.remove(action)


def selected_points(lattice_obj, counts) -> np.ndarray:
    """Engine indices J of the lattice points selected in Edit Mode."""
    lat = lattice_obj.data
    sel = np.zeros(len(lat.points), dtype=bool)
    lat.points.foreach_get("select", sel)
    return np.sort(blender_order(counts)[sel])
