"""An assembly study's assembled variants out to CAE and CAD: one folder per part, the nominal and
each chosen variant as assembled (``parts/<name>/study.npz``'s ``assembled``), in the part's vertex
order: ``stl``, ``ply``, ``obj``, ``csv`` (``vertex,x,y,z,dx,dy,dz,d``, d along the normal), or
``inp`` / ``bdf``: each part's own deck with its node IDs kept and only its coordinates replaced
(every part must then have been read from a deck)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..geometry import decks
from ..study.export import DECK_FORMATS, MESH_WRITERS, check_deck_format, deck_of, parse_variants, write_csv
from ..study.folders import check_output, staging_folder
from .result import part_folder

__all__ = ["is_assembly_study", "export_assembly", "FORMATS"]

FORMATS = ("stl", "ply", "obj", "csv", "inp", "bdf")


def is_assembly_study(folder) -> bool:
    """Whether ``folder`` holds an assembly study (its summary says so and it has ``parts/``)."""
    path = Path(folder) / "summary.json"
    try:
        return json.loads(path.read_text(encoding="utf-8")).get("kind") == "assembly" and \
            (Path(folder) / "parts").is_dir()
    except (OSError, ValueError):
        return False


def export_assembly(study_dir, fmt: str, variants=None, out=None, overwrite: bool = False, progress=None):
    """Write every part's nominal and assembled variants ``variants`` (``"1-3,7"``, 1-based; None:
    all K) into ``out/<part>/`` (default ``<study_dir>_<fmt>``). Returns (folder, files)."""
    fmt = str(fmt).lower()
    if fmt not in FORMATS:
        raise ValueError(f"an assembly's parts export as {', '.join(FORMATS)}, not {fmt!r}")
    study_dir = Path(study_dir)
    out = Path(out) if out is not None else study_dir.with_name(f"{study_dir.name}_{fmt}")
    check_output(out, overwrite, inputs=(study_dir,))
    summary = json.loads((study_dir / "summary.json").read_text(encoding="utf-8"))
    names = [p["name"] for p in summary["parts"]]
    bundles = {n: np.load(part_folder(study_dir, n) / "study.npz") for n in names}
    chosen = parse_variants(variants, int(len(bundles[names[0]]["assembled"])))
    sources = {n: _deck_spec(part_folder(study_dir, n), fmt) for n in names} if fmt in DECK_FORMATS else {}
    total, done, written = len(names) * (len(chosen) + 1), 0, []
    with staging_folder(out, kind="export", overwrite=overwrite, inputs=(study_dir,)) as tmp:
        for name in names:
            b = bundles[name]
            folder = Path(tmp) / name                 # a checked name (part_folder above): one folder inside
            folder.mkdir()
            X0, faces, normals = b["vertices"], b["faces"], b["normals"]
            for q in [0] + list(chosen):
                U = np.zeros_like(X0) if q == 0 else b["assembled"][q - 1]
                file = ("nominal" if q == 0 else f"variant_{q:04d}") + "." + fmt
                if fmt in DECK_FORMATS:
                    text, deck_format, ids, mm, suffix = sources[name]
                    file = file.rsplit(".", 1)[0] + suffix
                    coords = dict(zip((int(i) for i in ids), (X0 + U) / mm))
                    (folder / file).write_bytes(decks.replace_nodes(text, deck_format, coords).encode("latin-1"))
                elif fmt == "csv":
                    write_csv(folder / file, X0, X0 + U, np.einsum("vc,vc->v", U, normals))
                else:
                    MESH_WRITERS[fmt](folder / file, X0 + U, faces)
                written.append(f"{name}/{file}")
                done += 1
                if progress:
                    progress(done, total)
    return out, written


def _deck_spec(part_dir: Path, fmt: str):
    """(text, format, node IDs, mm per deck unit, suffix) of a part made from a deck; refused, naming
    the part, for one that was not."""
    summary = json.loads((part_dir / "summary.json").read_text(encoding="utf-8"))
    try:
        path, text, deck_format = deck_of(part_dir, summary)
    except ValueError as exc:
        raise ValueError(f"part '{part_dir.name}': {exc}") from None
    check_deck_format(fmt, deck_format, path.suffix)
    ids = np.load(part_dir / "study.npz")["node_ids"]
    mm = float(summary["part"]["source"].get("mm_per_unit", 1.0))
    return text, deck_format, ids, mm, ".inp" if deck_format == "abaqus" else ".bdf"
