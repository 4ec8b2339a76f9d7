"""Shell meshes from CAE decks (Abaqus .inp, Nastran .bdf / .nas) with meshio:
S3 / CTRIA3 triangles and S4 / S4R / CQUAD4 quadrilaterals (the corner nodes of
higher-order shells)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ... import core

#: The deck formats, by suffix: the engine's one table (the deck reader and exporter use it too).
FORMATS = core.geometry.decks.FORMATS
_SHELLS = {"triangle": 3, "triangle6": 3, "quad": 4, "quad8": 4, "quad9": 4}


def read_deck(path, with_ids: bool = False) -> tuple:
    """Nodes and shell faces of a deck (``with_ids``: and the node IDs of the vertices).

    Returns
    -------
    vertices : ndarray (V, 3)
        Node coordinates of the shell nodes, in the deck's units.
    faces : list of ndarray
        One (F, 3) array of triangles and / or one (F, 4) of quads (indices into vertices).
    notes : list of str
    node_ids : ndarray (V,) int, with ``with_ids``
        The deck's ID of each vertex (for exporting the deck with new coordinates).

    Raises
    ------
    ValueError
        Unknown extension, unreadable deck, or no shell elements.
    """
    path = Path(path)
    fmt = FORMATS.get(path.suffix.lower())
    if fmt is None:
        raise ValueError(f"unknown CAE deck '{path.suffix}'; use .inp (Abaqus) or .bdf / .nas (Nastran)")
    if not path.is_file():
        raise ValueError(f"CAE deck not found: {path}")
    try:
        import meshio
    except ImportError:  # pragma: no cover - meshio is a bundled dependency
        raise ValueError("reading CAE decks needs the meshio package") from None
    cards = core.geometry.deck_checks.check_deck(path)     # a bad card named by its ID and line, not by meshio
    reader = {"abaqus": meshio.abaqus.read, "nastran": meshio.nastran.read}[fmt]   # raises, never exits
    try:
        m = reader(str(path))
    except Exception as exc:  # meshio raises many kinds of errors on bad decks
        raise ValueError(cards.unreadable(str(exc))) from None
    notes = cards.notes()                           # elements left out, mid-side nodes, by the deck's own types
    blocks = {3: [], 4: []}
    for cell in m.cells:
        k = _SHELLS.get(cell.type)
        if k is not None:
            blocks[k].append(np.asarray(cell.data)[:, :k])
    faces = [np.concatenate(b) for b in blocks.values() if b]
    if not faces:
        raise ValueError(f"{path.name} has no shell elements (S3, S4, S4R, CTRIA3, CQUAD4)")
    used = np.unique(np.concatenate([f.ravel() for f in faces]))
    remap = np.full(len(m.points), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    if len(used) < len(m.points):
        n = len(m.points) - len(used)
        nodes = "1 node" if n == 1 else f"{n} nodes"
        notes.append(f"left out {nodes} that {'is' if n == 1 else 'are'} no shell's corner (mid-side nodes, "
                     "nodes of the elements left out, or of none)" if notes else f"left out {nodes} no element uses")
    points = np.asarray(m.points, dtype=float)
    if points.shape[1] == 2:
        points = np.column_stack([points, np.zeros(len(points))])
    if not with_ids:
        return points[used], [remap[f] for f in faces], notes
    ids = core.geometry.decks.node_ids(path, points)
    return points[used], [remap[f] for f in faces], notes, ids[used]


def source_info(path, mm_per_unit: float) -> dict:
    """What a study records of the deck it was made from (``summary["part"]["source"]``)."""
    import hashlib
    path = Path(path)
    return {"kind": "deck", "file": path.name, "suffix": path.suffix.lower(), "format": FORMATS[path.suffix.lower()],
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "mm_per_unit": float(mm_per_unit)}


def deck_material(path) -> dict | None:
    """Thickness, E and nu of an Abaqus / CalculiX deck's first ``*SHELL SECTION`` and ``*ELASTIC``
    (None for other files or when the deck has neither)."""
    path = Path(str(path))
    if path.suffix.lower() != ".inp" or not path.is_file():
        return None
    out = {}
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    for i, line in enumerate(lines):
        key = line.strip().upper()
        data = lines[i + 1].split(",") if i + 1 < len(lines) else []
        try:
            if key.startswith("*SHELL SECTION") and "thickness" not in out:
                out["thickness"] = float(data[0])
            elif key.startswith("*ELASTIC") and "E" not in out:
                out["E"], out["nu"] = float(data[0]), float(data[1])
        except (ValueError, IndexError):
            continue
    return out or None
