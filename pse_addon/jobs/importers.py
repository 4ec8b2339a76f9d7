"""Meshes from files through Blender's own importers, keeping the file's coordinates."""

from __future__ import annotations

import struct
from pathlib import Path

import bpy
import numpy as np
from mathutils import Matrix

from ... import core
from .. import names
from . import cae

UNITS_MM = {"mm": 1.0, "m": 1000.0, "in": 25.4}
#: glTF's unit is the metre by its specification: a glTF part is read in metres unless --unit says otherwise.
GLTF_MM_PER_UNIT = 1000.0
POINT_FORMATS = (".xyz", ".csv", ".txt", ".npy")


def read_points(spec, mm_per_unit: float = 1.0) -> np.ndarray:
    """Points (N, 3) in mm from ``.xyz`` / ``.txt`` (whitespace), ``.csv`` or ``.npy``: x y z per row."""
    p = Path(spec).resolve()
    if not p.is_file():
        raise ValueError(f"measured file not found: {p}")
    ext = p.suffix.lower()
    try:
        pts = np.load(p) if ext == ".npy" else np.loadtxt(p, delimiter="," if ext == ".csv" else None, ndmin=2)
    except Exception as exc:
        raise ValueError(f"could not read {p.name} as points: {exc}") from None
    pts = np.asarray(pts, dtype=float)
    if pts.ndim != 2 or pts.shape[1] < 3:
        raise ValueError(f"{p.name} must hold x y z per line (got shape {pts.shape})")
    return pts[:, :3] * mm_per_unit


def import_part(spec: str, scene):
    """Import a part: ``file.stl|obj|ply|gltf|glb``, a CAE deck ``file.inp|bdf|nas`` or ``file.blend:ObjectName``.

    Returns (object, mm_per_unit from the file or None): glTF is in metres by its specification
    (1000); the other formats carry no unit.

    Raises
    ------
    ValueError
        Missing file, unknown format, a file that holds no mesh, or an object
        name not in the .blend.
    """
    path_text, _, obj_name = spec.partition(".blend:")
    if obj_name:
        return _from_blend(Path(path_text + ".blend").resolve(), obj_name, scene)
    path = Path(spec).resolve()
    if not path.is_file():
        raise ValueError(f"mesh file not found: {path}")
    ext = path.suffix.lower()
    if ext in core.geometry.mesh_files.FORMATS:
        try:
            core.geometry.mesh_files.check_finite(path)     # the file's own numbers, before Blender reads them as 0
        except (OSError, UnicodeDecodeError, struct.error, KeyError, IndexError, TypeError) as exc:
            raise ValueError(f"could not read {path.name}: {exc}") from None
    if ext in cae.FORMATS:
        deck = cae.read_deck_part(path)
        # NaN, infinite and float32-overflowing node coordinates were refused naming the node's ID
        # and line (core.geometry.decks.node_ids)
        from ..scene.mesh import create_part_object
        # Decks carry no unit: create the part in deck units, one unit per scene unit.
        saved = scene.unit_settings.scale_length
        scene.unit_settings.scale_length = 0.001
        obj = create_part_object(path.stem, deck.vertices, deck.faces, scene, deck.groups)   # its sets as groups
        scene.unit_settings.scale_length = saved
        obj[names.IMPORT_NOTES] = deck.notes
        mark_deck(obj, path, deck.node_ids, None, deck.element_ids)
        return obj, None
    before = set(bpy.data.objects)
    try:
        if ext == ".stl":
            bpy.ops.wm.stl_import(filepath=str(path), forward_axis="Y", up_axis="Z")
        elif ext == ".obj":
            bpy.ops.wm.obj_import(filepath=str(path), forward_axis="Y", up_axis="Z")
        elif ext == ".ply":
            bpy.ops.wm.ply_import(filepath=str(path), forward_axis="Y", up_axis="Z")
        elif ext in (".gltf", ".glb"):
            bpy.ops.import_scene.gltf(filepath=str(path))
        elif ext == ".blend":
            raise ValueError(f"name the object inside the .blend: {path}:ObjectName")
        else:
            raise ValueError(f"unknown mesh format '{ext}' ({path.name}); use STL, OBJ, PLY, glTF, "
                             ".inp, .bdf, .nas or file.blend:Object")
    except RuntimeError as exc:
        raise ValueError(f"could not read {path.name}: {str(exc).strip()}") from None
    new = [o for o in bpy.data.objects if o not in before]
    meshes = [o for o in new if o.type == "MESH" and len(o.data.vertices)]
    for o in new:
        if o not in meshes:
            bpy.data.objects.remove(o)
    if not meshes:
        raise ValueError(f"{path.name} holds no mesh (or only empty ones)")
    obj = _join(meshes)
    obj.name = path.stem
    if ext in (".gltf", ".glb"):
        # glTF is Y-up by definition and Blender turns it Z-up; undo that to keep the file's axes.
        obj.data.transform(Matrix(((1, 0, 0, 0), (0, 0, 1, 0), (0, -1, 0, 0), (0, 0, 0, 1))))
        obj.matrix_world = Matrix.Identity(4)
        return obj, GLTF_MM_PER_UNIT
    obj.data.transform(obj.matrix_basis)      # bake any importer transform into the data
    obj.matrix_basis = Matrix.Identity(4)
    obj[names.SOURCE_MESH] = str(path)        # its own (float64) coordinates: scene.mesh.own_coordinates
    notes = core.geometry.mesh_files.face_notes(path)
    if notes:
        obj[names.IMPORT_NOTES] = notes
    return obj, None


def _join(meshes):
    if len(meshes) == 1:
        return meshes[0]
    with bpy.context.temp_override(active_object=meshes[0], selected_editable_objects=meshes,
                                   selected_objects=meshes):
        bpy.ops.object.join()
    return meshes[0]


def _from_blend(path: Path, name: str, scene):
    if not path.is_file():
        raise ValueError(f".blend file not found: {path}")
    try:
        with bpy.data.libraries.load(str(path), link=False) as (src, dst):
            if name not in src.objects:
                have = ", ".join(sorted(src.objects)[:10]) or "none"
                raise ValueError(f"no object '{name}' in {path.name}; it has: {have}")
            dst.objects = [name]
            dst.scenes = src.scenes[:1]
    except OSError as exc:
        raise ValueError(f"could not read {path.name}: {exc}") from None
    obj = dst.objects[0]
    if obj is not None and obj.type == "MESH" and len(obj.data.vertices):
        co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
        obj.data.vertices.foreach_get("co", co)
        bad = ~np.isfinite(co.reshape(-1, 3)).all(axis=1)
        if bad.any():
            raise ValueError(f"'{name}' in {path.name}: {int(bad.sum())} vertices have NaN or infinite "
                             f"coordinates; the first is vertex {int(np.argmax(bad))}")
    mm = None
    if dst.scenes:
        mm = 1000.0 * dst.scenes[0].unit_settings.scale_length
        for sc in dst.scenes:
            bpy.data.scenes.remove(sc)
    if obj is None or obj.type != "MESH":
        raise ValueError(f"'{name}' in {path.name} is not a mesh object")
    if obj.name not in scene.collection.objects:
        scene.collection.objects.link(obj)
    return obj, mm


def mark_deck(obj, path, node_ids, mm_per_deck_unit, element_ids=None) -> None:
    """Remember on a part imported from a deck its file, node IDs, element IDs (where the reader
    gives them) and unit (for exporting the deck, and for naming the deck's own IDs in messages).
    ``mm_per_deck_unit`` None: the command line's ``--unit`` decides later."""
    obj.data.attributes.new(names.NODE_ID, "INT", "POINT").data.foreach_set("value", np.asarray(node_ids, dtype=np.int32))
    if element_ids is not None and len(element_ids) == len(obj.data.polygons):
        obj.data.attributes.new(names.ELEMENT_ID, "INT", "FACE").data.foreach_set(
            "value", np.asarray(element_ids, dtype=np.int32))
    obj[names.SOURCE_DECK] = str(Path(path).resolve())
    if mm_per_deck_unit is not None:
        obj[names.SOURCE_DECK + "_mm"] = float(mm_per_deck_unit)


def deck_element_ids(obj):
    """The deck element IDs of a part's faces, for a part imported from an Abaqus deck (else None)."""
    return _deck_ids(obj, names.ELEMENT_ID, "FACE", len(obj.data.polygons))


def deck_node_ids(obj):
    """The deck node IDs of a part imported from a CAE deck (None for other parts)."""
    return _deck_ids(obj, names.NODE_ID, "POINT", len(obj.data.vertices))


def _deck_ids(obj, name: str, domain: str, count: int):
    attr = obj.data.attributes.get(name)
    if attr is None or attr.data_type != "INT" or attr.domain != domain:
        return None
    ids = np.empty(count, dtype=np.int32)
    attr.data.foreach_get("value", ids)
    return ids.astype(np.int64)
