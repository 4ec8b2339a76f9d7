"""File > Export > PSE Variants: the active part's nominal and variants, written with
:mod:`core.study.export` from what the part holds (its stored study, and for a part imported from a CAE
deck, the deck and its node IDs)."""

from __future__ import annotations

import re
from pathlib import Path

from ... import core
from .. import names, runner, units
from ..properties import config_store
from ..scene import mesh, store
from . import importers


def _file_name(name: str) -> str:
    """An object's name as one file name: characters a path could read as folders ('/', '\\', '..'
    at the start) become '_', so the export folder lies in the folder the user chose."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name).lstrip(".") or "part"


def deck_spec(part, scene, fmt: str, n_vertices: int):
    """(text, format, node IDs, mm per deck unit) of a part imported from a deck, for inp / bdf.

    Raises
    ------
    ValueError
        The part was not imported from a deck, the deck is gone, or it is the other format.
    """
    path = part.get(names.SOURCE_DECK)
    ids = importers.deck_node_ids(part)
    if not path or ids is None or len(ids) != n_vertices:
        raise ValueError(f"'{part.name}' was not imported from a CAE deck: export it as STL, PLY, OBJ or CSV")
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"the deck '{part.name}' was imported from is gone: {path}")
    deck_format = core.geometry.decks.FORMATS[path.suffix.lower()]
    core.study.export.check_deck_format(fmt, deck_format, path.suffix)
    mm = float(part.get(names.SOURCE_DECK + "_mm", units.mm_per_unit(scene)))
    return core.geometry.decks.read_text(path), deck_format, ids, mm


def export_part(context, part, folder, fmt: str, variants=None, overwrite: bool = False, progress=None):
    """Write ``folder/<part>_<fmt>/`` with the nominal and the chosen variants (``"1-10,25"``).

    Returns (output folder, file names).
    """
    res = store.load_results(part)
    if res is None or not res.get("n_variants"):
        raise ValueError(f"'{part.name}' has no variants yet: generate variants first")
    fmt = fmt.lower()
    chosen = core.study.export.parse_variants(variants or None, res["n_variants"])
    geo = mesh.read_part(part, context.evaluated_depsgraph_get(), context.scene)
    env = res["envelope"]
    V = geo.vertices
    W = env.weights(V, outside="clamp")
    N = runner.safe_normals(geo)
    deck = deck_spec(part, context.scene, fmt, len(V)) if fmt in core.study.export.DECK_FORMATS else None
    reference = runner.study_reference(config_store.config_of(part), env, W, geo, N, res) \
        if fmt == "csv" else None
    out = Path(folder) / f"{_file_name(part.name)}_{fmt}"
    with core.study.folders.staging_folder(out, kind="export", overwrite=overwrite) as tmp:
        files = core.study.export.write_variant_files(tmp, fmt, V, geo.faces, N, W, res["displacements"], chosen,
                                                reference, deck, progress)
    return out, files
