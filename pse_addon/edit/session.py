"""Edit Control Net: the envelope lattice as the part's live control.

While a part is being edited, moving a point of its edit lattice (grab in Edit Mode, or
``points[i].co_deform`` from a script, then a depsgraph update) deforms the part by the exact PSE map
``x + sum_J W_J(u, v, w) dP_J`` of its basis — not Blender's Lattice modifier, which is a different
spline — with ``dP_J`` the point's move in the part's space (mm). Each update writes the edited shape
into a temporary shape key, the deviation heat map of the edit, the edit's rho and whether every
moved point stays inside its zone (the sphere of a point outside turns red).

The session (weights, normals, limits, reference) lives in this module while the part is edited:
it is interactive state, rebuilt by :func:`begin` and dropped by :func:`end` or when a file loads.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import bpy
import numpy as np
from bpy.app.handlers import persistent
from mathutils import Matrix

from ... import core
from .. import names, runner
from ..properties import config_store
from ..scene import colormaps, made, mesh, store, variants, zones
from ..scene import lattice as bridge_lattice
from . import live


@dataclass
class Session:
    """What an update needs, computed once by :func:`begin` (arrays in the part's space, mm)."""

    part: str
    lattice: str
    shape: live.LiveShape  # weights, normals, limits, reference and the update's buffers
    radii: np.ndarray           # (g,)
    frozen: np.ndarray          # (g,) bool
    order: np.ndarray           # (g,) engine index of each lattice point (Blender order)
    rest: np.ndarray            # (g, 3) lattice-space rest positions, Blender order
    axes: np.ndarray            # (3, 3) envelope axes (rows u, v, w)
    size: np.ndarray            # (3,) envelope size, mm
    saved: dict = field(default_factory=dict)
    displacements: np.ndarray | None = None     # (g, 3) of the last update
    outside: np.ndarray | None = None           # (g,) bool: the points shown outside their zones
    rho: float = 0.0
    inside: bool = True
    seconds: float = 0.0        # the last update's time

    @property
    def weights(self):
        """W (V, g) of the part's vertices, stored by columns."""
        return self.shape.W


SESSIONS: dict[str, Session] = {}


def session_of(part) -> Session | None:
    return SESSIONS.get(part.name)


def begin(context, part) -> Session:
    """Start editing ``part``'s control net (its zones must be computed).

    Raises
    ------
    ValueError
        No zones yet, already editing, or the part is not in Object Mode.
    """
    if part.name in SESSIONS:
        raise ValueError(f"'{part.name}' is already being edited: keep or discard the edit first")
    results = store.load_results(part)
    if results is None or "radii" not in results:
        raise ValueError(f"'{part.name}' has no zones yet: compute the zones first")
    if part.mode != "OBJECT":
        raise ValueError("switch the part to Object Mode first")
    cfg = config_store.config_of(part)
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    env = results["envelope"]
    V = geo.vertices
    W = live.column_weights(env, V)
    N = runner.safe_normals(geo)
    limits = core.study.preparation.resolve_limits(cfg, len(V), geo.groups or {})
    reference = runner.study_reference(cfg, env, W, geo, N, results)
    # Scene writes from here on.
    saved = _remember(part)
    variants.ensure_basis(part)
    key = part.data.shape_keys
    basis = np.empty(len(V) * 3, dtype=np.float32)
    key.reference_key.points.foreach_get("co", basis)      # points: raw access (data goes item by item: 90x slower)
    kb = made.add_shape_key(part, names.EDIT_KEYS, names.EDIT_KEY)    # the name it got, if the user has a PSE_edit
    kb.points.foreach_set("co", basis)
    part.active_shape_key_index = list(key.key_blocks).index(kb)
    part.show_only_shape_key = True          # the edit alone, whatever the frame's variant
    mesh.set_color_attribute(part.data, names.EDIT_COLOR, colormaps.deviation_colors(np.zeros(len(V))))
    mesh.show_color_attribute(part.data, names.EDIT_COLOR)
    lattice = _edit_lattice(part, env, geo.mm_per_unit)
    envelope = bridge_lattice.find_lattice(part)
    if envelope is not None:
        envelope.hide_viewport = True
    rest = np.empty(len(lattice.data.points) * 3, dtype=np.float32)
    lattice.data.points.foreach_get("co_deform", rest)
    shape = live.LiveShape(W, N, V, reference, limits.lower, limits.upper, limits.required,
                                basis.reshape(-1, 3), geo.mm_per_unit)
    session = Session(part.name, lattice.name, shape,
                      np.asarray(results["radii"], dtype=float), np.asarray(results["frozen"], dtype=bool),
                      bridge_lattice.blender_order(env.counts), rest.reshape(-1, 3).astype(float),
                      env.axes, env.size, saved)
    SESSIONS[part.name] = session
    _select_only(context, lattice)
    part.pse.editing = True
    update(part, force=True)
    return session


def _remember(part) -> dict:
    me = part.data
    active = me.color_attributes.active_color
    return {"show_only": part.show_only_shape_key, "active_key": part.active_shape_key_index,
            "active_color": active.name if active is not None else None,
            "render_color": me.color_attributes.render_color_index,
            "had_keys": me.shape_keys is not None}


def _edit_lattice(part, env, mm_per_unit):
    """A lattice without shape keys or animation at the envelope's rest points, parented to the part."""
    name = names.edit_lattice_name(part.name)
    old = bpy.data.objects.get(name)
    if old is not None and old.get(names.MARK):
        _remove_object(old)
    lat = bpy.data.lattices.new(name)
    obj = bpy.data.objects.new(name, lat)
    mesh.collection_of(part).objects.link(obj)
    lat.points_u, lat.points_v, lat.points_w = env.counts
    lat.interpolation_type_u = lat.interpolation_type_v = lat.interpolation_type_w = "KEY_LINEAR"
    obj.parent = part
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.matrix_basis = bridge_lattice.frame_matrix(env, mm_per_unit)
    pts = bridge_lattice.local_points(env)[bridge_lattice.blender_order(env.counts)]
    lat.points.foreach_set("co_deform", pts.astype(np.float32).ravel())
    obj.show_in_front = True
    obj[names.MARK] = True
    obj[names.PART] = part.name
    return obj


def _select_only(context, obj) -> None:
    for o in context.view_layer.objects:
        if o.select_get():
            o.select_set(False)
    obj.select_set(True)
    context.view_layer.objects.active = obj


def _lattice_points(obj) -> np.ndarray:
    """The lattice's current points (lattice space, Blender order): its Edit Mode copy while editing."""
    data = obj.data               # in Edit Mode, Blender's lattice points are the edit copy's
    co = np.empty(len(data.points) * 3, dtype=np.float32)
    data.points.foreach_get("co_deform", co)
    return co.reshape(-1, 3).astype(float)


def displacements(session: Session, points_local) -> np.ndarray:
    """Control-point moves dP (g, 3), mm, engine order, from lattice-space points (Blender order)."""
    moved = (np.asarray(points_local) - session.rest) * session.size        # along u, v, w, mm
    dP = np.empty_like(moved)
    dP[session.order] = moved @ session.axes
    return dP


def update(part, force: bool = False) -> Session | None:
    """Deform the part by the edit lattice's moves (no-op if nothing moved, unless ``force``)."""
    session = SESSIONS.get(part.name)
    lattice = bpy.data.objects.get(session.lattice) if session is not None else None
    if lattice is None:
        return None
    t0 = time.perf_counter()
    dP = displacements(session, _lattice_points(lattice))
    if not force and session.displacements is not None and np.array_equal(dP, session.displacements):
        return session
    session.rho = session.shape.move(dP, whole=force)
    kb = made.shape_keys(part, names.EDIT_KEYS)[0]
    kb.points.foreach_set("co", session.shape.coordinates.ravel())
    part.data.color_attributes[names.EDIT_COLOR].data.foreach_set("color", session.shape.colors().ravel())
    moved = np.linalg.norm(dP, axis=1)
    outside = moved > np.where(session.frozen, 0.0, session.radii) * (1 + 1e-9) + 1e-9
    session.inside = not bool(outside.any())
    if session.outside is None or not np.array_equal(outside, session.outside):   # only when it changes
        zones.mark_outside(part, outside)
        session.outside = outside
    session.displacements = dP
    s = part.pse
    s["edit_rho"], s["edit_inside"] = session.rho, session.inside
    part.data.update()
    session.seconds = time.perf_counter() - t0
    return session


def end(context, part, keep: bool) -> str | None:
    """Stop editing: ``keep`` stores the edit as ``PSE_edit_NNN`` (returns its name); otherwise the
    part is left exactly as before :func:`begin`."""
    session = SESSIONS.get(part.name)
    if session is None:
        raise ValueError(f"'{part.name}' is not being edited")
    lattice = bpy.data.objects.get(session.lattice)
    if lattice is not None and lattice.mode == "EDIT":
        update(part)
        with context.temp_override(active_object=lattice, object=lattice):
            bpy.ops.object.mode_set(mode="OBJECT")
    else:
        update(part)
    key = part.data.shape_keys
    kb = made.shape_keys(part, names.EDIT_KEYS)[0]
    kept = None
    if keep:
        taken = {k.name for k in key.key_blocks}
        n = 1
        while names.KEPT_EDIT_KEY.format(n) in taken:
            n += 1
        kept = names.KEPT_EDIT_KEY.format(n)
        co = np.empty(len(kb.points) * 3, dtype=np.float32)
        kb.points.foreach_get("co", co)                 # the key as it is (whatever else edited it)
        new = part.shape_key_add(name=kept, from_mix=False)
        new.relative_key = key.reference_key
        new.points.foreach_set("co", co)
        new.value = 0.0
        edits = json.loads(part.get(names.EDITS, "{}"))
        edits[kept] = {"rho": session.rho, "inside": session.inside,
                       "displacements_mm": np.round(session.displacements, 12).tolist()}
        part[names.EDITS] = json.dumps(edits)
    made.remove_shape_keys(part, names.EDIT_KEYS)
    _restore(part, session.saved)
    if lattice is not None:
        _remove_object(lattice)
    envelope = bridge_lattice.find_lattice(part)
    if envelope is not None:
        envelope.hide_viewport = False
    zones.mark_outside(part, np.zeros(len(session.radii), dtype=bool))
    del SESSIONS[part.name]
    part.pse.editing = False
    _select_only(context, part)
    return kept


def _restore(part, saved) -> None:
    me = part.data
    attr = me.color_attributes.get(names.EDIT_COLOR)
    if attr is not None:
        me.color_attributes.remove(attr)
    if saved["active_color"] and saved["active_color"] in me.color_attributes:
        me.color_attributes.active_color_name = saved["active_color"]
        me.color_attributes.render_color_index = saved["render_color"]
    key = me.shape_keys
    if not saved["had_keys"] and key is not None and len(key.key_blocks) == 1 and part.get(names.MADE_BASIS):
        part.shape_key_remove(key.key_blocks[0])
        del part[names.MADE_BASIS]
    part.show_only_shape_key = saved["show_only"]
    if part.data.shape_keys is not None:
        part.active_shape_key_index = min(saved["active_key"], len(part.data.shape_keys.key_blocks) - 1)
    me.update()


def _remove_object(obj) -> None:
    data = obj.data
    bpy.data.objects.remove(obj)
    if data is not None and data.users == 0:
        bpy.data.lattices.remove(data)


def kept_edits(part) -> dict:
    """rho, inside and dP (mm) of the edits kept on ``part``, by shape key name."""
    return json.loads(part.get(names.EDITS, "{}"))


@persistent
def on_depsgraph_update(scene, depsgraph) -> None:
    """Follow the edit lattices: a moved point updates its part."""
    if not SESSIONS:
        return
    lattices = {s.lattice: s.part for s in SESSIONS.values()}
    for u in depsgraph.updates:
        name = getattr(u.id, "name", None)
        if name in lattices and u.is_updated_geometry:
            part = bpy.data.objects.get(lattices[name])
            if part is not None:
                update(part)


@persistent
def on_load(*_args) -> None:
    """A file loaded: the sessions of the previous file are gone with it."""
    SESSIONS.clear()


def register() -> None:
    if on_depsgraph_update not in bpy.app.handlers.depsgraph_update_post:
        bpy.app.handlers.depsgraph_update_post.append(on_depsgraph_update)
    if on_load not in bpy.app.handlers.load_pre:
        bpy.app.handlers.load_pre.append(on_load)


def unregister() -> None:
    for handlers, fn in ((bpy.app.handlers.depsgraph_update_post, on_depsgraph_update),
                         (bpy.app.handlers.load_pre, on_load)):
        if fn in handlers:
            handlers.remove(fn)
    SESSIONS.clear()
