"""Variants on the timeline: relative shape keys PSE_0001... on the part and on
its lattice, keyed 0/1/0 with constant interpolation so that frame f shows
variant f, and the scene frame range covering them.

The keys are animated by an action of ours on an NLA track of its own
("PSE variants"), never as the active action: an action, NLA track or driver
the user had on the shape keys stays as it was and keeps animating their keys.
Everything made here is tagged (``names.MARK``), the shape keys by the record of
:mod:`.made`, and only tagged data is removed: the user's own ``PSE_...`` keys stay.
"""

from __future__ import annotations

import re

import bpy
import numpy as np

from ... import core
from .. import compat, names
from . import made
from .lattice import blender_order, local_points

#: Roles of the variant keys in the record of :mod:`.made`.
FREE_KEYS, RESTRAINED_KEYS = "variants", "variants_restrained"
#: The names earlier versions gave variant keys without recording them (see :func:`_adopt_unrecorded`).
_UNRECORDED = re.compile(r"PSE_(R_)?\d{4}")


def write_variants(part, lattice, env, W, displacements_mm, mm_per_unit, scene, restrained_mm=None) -> None:
    """Replace the variant shape keys of ``part`` (and ``lattice``) and key them on frames 1..K.

    Parameters
    ----------
    W : ndarray or sparse (V, g)
        Envelope weights of the part's vertices, float64 or float32 (the keys are float32 either way).
    displacements_mm : ndarray (K, g, 3)
    restrained_mm : callable, optional
        ``restrained_mm(variants)`` gives the restrained displacement fields (k, V, 3), mm, of the
        variants in the slice ``variants`` (compliant studies; asked a few variants at a time, never
        all K at once): a second set of keys ``PSE_R_####`` on their own track, shown by default
        (see :func:`show_state`).
    """
    remove_variants(part)
    K = len(displacements_mm)
    me = part.data
    n = len(me.vertices)
    ensure_basis(part)
    key = me.shape_keys
    rest = np.empty(n * 3, dtype=np.float32)
    key.reference_key.points.foreach_get("co", rest)      # points: raw access, data goes item by item
    rest = rest.reshape(-1, 3)
    # A few variants' offsets per product, (V, g) @ (g, k * 3): never all K at once in float64
    # (at a million vertices and K = 50 that would be 1.2 GB).
    # In W's precision: a float32 W times float64 moves would be upcast whole (V x g) first.
    dP_all = (np.asarray(displacements_mm, dtype=float) / mm_per_unit).astype(W.dtype, copy=False)
    co = np.empty((n, 3), dtype=np.float32)
    chunks = core.runtime.budget.variant_chunks(n, K, per_vertex=3)
    # One buffer for every chunk's offsets: a new array per chunk left a hole in the heap beside each
    # key Blender allocated in it (0.3 GB at a million vertices and K = 50).
    dense = isinstance(W, np.ndarray)
    buf = np.empty(n * 3 * (chunks[0].stop - chunks[0].start), dtype=dP_all.dtype) if dense and K else None
    for sl in chunks:
        # Offsets by coordinate, (k 3, n): row 3 i + c is coordinate c of the chunk's variant i. Each
        # key is then three adds over n values; over an (n, 3) slice numpy loops over rows of three
        # (9 ms a key at 100k vertices, against 1.3 ms).
        dP = dP_all[sl].transpose(0, 2, 1).reshape(-1, env.g)                 # (k 3, g)
        if dense:
            rows = np.matmul(dP, W.T, out=buf[:n * len(dP)].reshape(len(dP), n))
        else:
            rows = np.asarray(W @ dP.T).T                                    # (k 3, n), a view
        for i, q in enumerate(range(sl.start, sl.stop)):
            kb = made.add_shape_key(part, FREE_KEYS, names.SHAPE_KEY.format(q + 1))
            for c in range(3):
                np.add(rest[:, c], rows[3 * i + c], out=co[:, c], casting="unsafe")
            kb.points.foreach_set("co", co.ravel())
    _key_frames(key, names.action_name(part.name), made.names_of(key, FREE_KEYS))
    if restrained_mm is not None:
        for sl in core.runtime.budget.variant_chunks(n, K, per_vertex=3):
            fields = restrained_mm(sl)
            for i, q in enumerate(range(sl.start, sl.stop)):
                kb = made.add_shape_key(part, RESTRAINED_KEYS, names.RESTRAINED_KEY.format(q + 1))
                np.add(rest, fields[i] / mm_per_unit, out=co, casting="unsafe")
                kb.points.foreach_set("co", co.ravel())
        _key_frames(key, names.action_name(part.name) + "_restrained", made.names_of(key, RESTRAINED_KEYS),
                    names.NLA_TRACK_RESTRAINED)
        show_state(part, "RESTRAINED")
    if lattice is not None:
        lat = lattice.data
        if lat.shape_keys is None:
            lattice.shape_key_add(name=names.BASIS, from_mix=False)
        order = blender_order(env.counts)
        lattice_keys = []
        for q in range(K):
            kb = lattice.shape_key_add(name=names.SHAPE_KEY.format(q + 1), from_mix=False)
            pts = local_points(env, displacements_mm[q])[order]
            kb.data.foreach_set("co", pts.astype(np.float32).ravel())
            lattice_keys.append(kb.name)
        _key_frames(lat.shape_keys, names.lattice_action_name(part.name), lattice_keys)
    scene.frame_start = 1
    scene.frame_end = max(1, K)
    if not scene.frame_start <= scene.frame_current <= scene.frame_end:
        scene.frame_current = 1


def show_state(part, state: str) -> None:
    """Play the free (``"FREE"``) or the restrained (``"RESTRAINED"``) shapes of the variants on the
    timeline (mutes the other track) and switch the heat map to that state's deviations."""
    key = part.data.shape_keys
    ad = key.animation_data if key is not None else None
    if ad is None:
        return
    tracks = {t.name: t for t in ad.nla_tracks}
    if names.NLA_TRACK_RESTRAINED not in tracks:
        return
    tracks[names.NLA_TRACK].mute = state == "RESTRAINED"
    tracks[names.NLA_TRACK_RESTRAINED].mute = state != "RESTRAINED"
    # A muted track no longer writes its keys: they would keep their last evaluated value.
    for kb in made.shape_keys(part, FREE_KEYS if state == "RESTRAINED" else RESTRAINED_KEYS):
        kb.value = 0.0
    from . import heatmap
    heatmap.set_state(part, state)


def check_shape_keys(part) -> None:
    """Refuse parts whose shape keys cannot carry relative variants (before anything is written)."""
    key = part.data.shape_keys
    if key is not None and not key.use_relative:
        raise ValueError(f"the shape keys of '{part.name}' are absolute (Relative is off); variants are "
                         "relative shape keys: switch Relative on, or study a copy of the part")


def _key_frames(key, action_name, key_names, track_name=names.NLA_TRACK) -> None:
    """Our action on its own NLA track: key block ``key_names[f - 1]`` is 1 on frame f and 0 on its
    neighbours (the names the keys really got, see :mod:`.made`)."""
    if track_name == names.NLA_TRACK:
        _remove_timeline(key)
    action = bpy.data.actions.new(action_name)
    action[names.MARK] = True
    constant = compat.interpolation_value("CONSTANT")
    paths = [f'key_blocks["{name}"].value' for name in key_names]
    curves, slot = compat.new_unassigned_fcurves(action, key, paths)
    for q, fc in enumerate(curves):
        f = q + 1
        fc.keyframe_points.add(3)
        fc.keyframe_points.foreach_set("co", [f - 1, 0.0, f, 1.0, f + 1, 0.0])
        fc.keyframe_points.foreach_set("interpolation", [constant] * 3)
        fc.update()
    ad = key.animation_data or key.animation_data_create()
    track = ad.nla_tracks.new()
    track.name = track_name
    strip = compat.nla_strip(track, track_name, 0, action, slot)
    strip.extrapolation = "HOLD"      # 0 beyond the last variant
    strip.blend_type = "REPLACE"


def _remove_timeline(key) -> None:
    """Remove our NLA track and action from a shape-key datablock (only what we tagged)."""
    ad = key.animation_data
    if ad is None:
        return
    for track in [t for t in ad.nla_tracks if t.name in (names.NLA_TRACK, names.NLA_TRACK_RESTRAINED)]:
        actions = [s.action for s in track.strips if s.action is not None and s.action.get(names.MARK)]
        if len(actions) != len(track.strips):
            continue                   # a track of that name the user made: not ours
        ad.nla_tracks.remove(track)
        for action in actions:
            if action.users == 0:
                bpy.data.actions.remove(action)


def remove_variants(part) -> None:
    """Remove the variant shape keys this extension made (the basis stays if other keys remain),
    their track and action; every other shape key stays, whatever its name."""
    key = part.data.shape_keys
    if key is not None:
        _adopt_unrecorded(key)
        _remove_timeline(key)
        made.remove_shape_keys(part, FREE_KEYS)
        made.remove_shape_keys(part, RESTRAINED_KEYS)
        key = part.data.shape_keys
        # The Basis goes only if this extension added it and nothing else uses the keys now.
        if key is not None and len(key.key_blocks) == 1 and part.get(names.MADE_BASIS) and not _animated(key):
            part.shape_key_remove(key.key_blocks[0])
            del part[names.MADE_BASIS]


def ensure_basis(part) -> None:
    """A Basis shape key for the part (remembered as ours if the part had no shape keys)."""
    if part.data.shape_keys is None:
        part.shape_key_add(name=names.BASIS, from_mix=False)
        part[names.MADE_BASIS] = True


def _adopt_unrecorded(key) -> None:
    """A file saved by an earlier version holds variant keys with no record: they are known as
    ours when our own tagged track plays them, and then only the names that version gave."""
    if made.names_of(key, FREE_KEYS) or made.names_of(key, RESTRAINED_KEYS):
        return
    ad = key.animation_data
    tracks = [t for t in ad.nla_tracks if t.name == names.NLA_TRACK] if ad is not None else []
    if not any(s.action is not None and s.action.get(names.MARK) for t in tracks for s in t.strips):
        return
    for kb in key.key_blocks:
        match = _UNRECORDED.fullmatch(kb.name)
        if match:
            made.remember(key, RESTRAINED_KEYS if match.group(1) else FREE_KEYS, kb.name)


def _animated(key) -> bool:
    ad = key.animation_data
    return ad is not None and (ad.action is not None or len(ad.nla_tracks) or len(ad.drivers))
