"""CAE decks (Abaqus / CalculiX ``.inp``, Nastran ``.bdf`` / ``.nas``) as text: where their nodes
are, and the same deck with new node coordinates and every other line kept byte for byte.

The reader of shells (meshio, in the Blender extension) gives the geometry; this module keeps the
deck itself, so that an exported variant runs in the solver that made the deck. Decks are handled
as bytes decoded as Latin-1 (one character per byte), so a round trip is exact whatever the
encoding and line endings.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .deck_numbers import calculix_number, nastran_number
from .mesh_files import unreadable_rows

FORMATS = {".inp": "abaqus", ".bdf": "nastran", ".nas": "nastran"}


@dataclass
class DeckNode:
    """A node card: its line numbers (a Nastran large-field card has two), ID and coordinates (deck units)."""

    lines: tuple
    node_id: int
    xyz: tuple
    style: str          # "abaqus", "free", "small", "large"


def read_text(path) -> str:
    """The deck's text, Latin-1 (one character per byte); an Abaqus deck with its ``*INCLUDE`` files
    inlined where they stand (:func:`core.geometry.deck_text.flatten`): the deck a study keeps and
    exports stands on its own."""
    path = Path(path)
    if FORMATS.get(path.suffix.lower()) == "abaqus":
        from .deck_text import flatten
        return flatten(path).text
    return path.read_bytes().decode("latin-1")


def deck_bytes(path) -> bytes:
    """The bytes of :func:`read_text`: what a study keeps of its deck (and its SHA-256)."""
    return read_text(path).encode("latin-1")


def _split(text: str) -> list:
    return text.splitlines(keepends=True)


def _ending(line: str) -> str:
    stripped = line.rstrip("\r\n")
    return line[len(stripped):]


def scan_nodes(text: str, fmt: str) -> list:
    """Node cards of a deck in file order.

    Raises
    ------
    ValueError
        A node card that cannot be read, or nodes the deck takes from another file.
    """
    lines = _split(text)
    return _scan_abaqus(lines) if fmt == "abaqus" else _scan_nastran(lines)


def _scan_abaqus(lines) -> list:
    nodes, in_nodes = [], False
    for i, raw in enumerate(lines):
        line = raw.strip()
        if not line or line.startswith("**"):
            continue
        if line.startswith("*"):
            key = line.upper().replace(" ", "")
            in_nodes = key.startswith("*NODE") and not key.startswith("*NODEOUTPUT") \
                and not key.startswith("*NODEPRINT") and not key.startswith("*NODEFILE")
            if in_nodes and "INPUT=" in key:
                raise ValueError("the deck reads its nodes from another file (*NODE, INPUT=): "
                                 "merge it into the deck to export")
            continue
        if in_nodes:
            fields = [f.strip() for f in line.split(",")]
            try:
                coords = tuple(float(f) if f else 0.0 for f in fields[1:4]) + (0.0,) * (4 - len(fields[:4]))
                nodes.append(DeckNode((i,), int(fields[0]), coords[:3], "abaqus"))
            except ValueError:
                raise ValueError(f"line {i + 1}: not a node line: {line[:60]!r}") from None
    return nodes


_NASTRAN_REAL = re.compile(r"^([+-]?(?:\d+\.?\d*|\.\d+))([+-]\d+)$")


def nastran_float(field: str) -> float:
    """A Nastran real: ``1.5``, ``1.5E-3``, ``1.5D-3`` or the short ``1.5-3``; blank is 0."""
    s = field.strip().upper().replace("D", "E")
    if not s:
        return 0.0
    m = _NASTRAN_REAL.match(s)
    if m and "E" not in s:
        s = f"{m.group(1)}E{m.group(2)}"
    return float(s)


def _fixed(line: str, width: int, count: int, start: int = 8) -> list:
    body = line.rstrip("\r\n")
    return [body[start + k * width: start + (k + 1) * width] for k in range(count)]


def _scan_nastran(lines) -> list:
    nodes = []
    i = 0
    while i < len(lines):
        line = lines[i]
        head = line[:8].strip().upper()
        try:
            if line.upper().startswith("GRID") and "," in line.split("$")[0]:
                fields = [f.strip() for f in line.rstrip("\r\n").split("$")[0].split(",")]
                if fields[0].upper() == "GRID*":
                    raise ValueError("large-field free-format GRID* cards are not supported")
                xyz = tuple(nastran_float(fields[k]) if k < len(fields) else 0.0 for k in (3, 4, 5))
                nodes.append(DeckNode((i,), int(fields[1]), xyz, "free"))
            elif head == "GRID*":
                f1 = _fixed(line, 16, 4)
                nxt = lines[i + 1] if i + 1 < len(lines) else ""
                if not nxt.startswith("*"):
                    raise ValueError("GRID* without its continuation line")
                f2 = _fixed(nxt, 16, 4)
                xyz = (nastran_float(f1[2]), nastran_float(f1[3]), nastran_float(f2[0]))
                nodes.append(DeckNode((i, i + 1), int(f1[0]), xyz, "large"))
                i += 1
            elif head == "GRID":
                f = _fixed(line, 8, 5)
                xyz = (nastran_float(f[2]), nastran_float(f[3]), nastran_float(f[4]))
                nodes.append(DeckNode((i,), int(f[0]), xyz, "small"))
        except (ValueError, IndexError) as exc:
            raise ValueError(f"line {i + 1}: GRID card not read ({exc}): {line.strip()[:60]!r}") from None
        i += 1
    return nodes


def _number(v: float, width: int | None = None) -> str:
    """A Nastran coordinate: the shortest text that reads back exactly, where it fits ``width``,
    else the most significant digits that do (at least 1e-6 mm at car-body sizes)."""
    return nastran_number(v, width)


def _same_point(card, xyz) -> bool:
    """The card's coordinates and ``xyz`` agree to the last bits (a deck in metres read as mm and
    back is not exact to the bit)."""
    a, b = np.asarray(card, dtype=float), np.asarray(xyz, dtype=float)
    return bool(np.all(np.abs(a - b) <= 4 * np.finfo(float).eps * np.maximum(np.abs(a), np.abs(b))))


def replace_nodes(text: str, fmt: str, coordinates: dict) -> str:
    """The deck with the coordinates of the nodes in ``coordinates`` (node ID -> (3,), deck units)
    replaced, and every other line (other nodes included) byte for byte.

    Abaqus node lines keep their ID; Nastran free-field cards stay free field, large-field cards
    large field, and small fixed-field cards become large-field cards (two lines: eight characters
    cannot hold 1e-6 mm), with their other fields (CP, CD, PS, SEID) kept.
    """
    lines = _split(text)
    nodes = scan_nodes(text, fmt)
    out = list(lines)
    for node in nodes:
        xyz = coordinates.get(node.node_id)
        if xyz is None or _same_point(node.xyz, xyz):
            continue                  # a node where it was keeps its card as written, byte for byte
        i = node.lines[0]
        line = lines[i]
        end = _ending(line)
        x, y, z = (float(c) for c in xyz)
        if node.style == "abaqus":
            first = line.rstrip("\r\n").split(",")[0]
            out[i] = f"{first}, {calculix_number(x)}, {calculix_number(y)}, {calculix_number(z)}{end}"
        elif node.style == "free":
            body, comment = (line.rstrip("\r\n").split("$", 1) + [None])[:2]
            fields = body.split(",")
            fields += [""] * (6 - len(fields))
            fields[3], fields[4], fields[5] = _number(x), _number(y), _number(z)
            out[i] = ",".join(fields) + (f"${comment}" if comment is not None else "") + end
        elif node.style == "large":
            f1 = _fixed(line, 16, 4)
            cont = lines[i + 1]
            f2 = _fixed(cont, 16, 4)
            tail1 = line.rstrip("\r\n")[72:]
            out[i] = (line[:8] + f1[0] + f1[1] + f"{_number(x, 16):>16s}" + f"{_number(y, 16):>16s}"
                      + tail1 + end)
            out[i + 1] = (cont[:8] + f"{_number(z, 16):>16s}" + "".join(f2[1:]).rstrip()
                          + cont.rstrip("\r\n")[72:] + _ending(cont))
        else:   # small field -> large field
            f = _fixed(line, 8, 8)
            cp, cd, ps, seid = f[1].strip(), f[5].strip(), f[6].strip(), f[7].strip()
            first = f"GRID*   {f[0].strip():<16s}{cp:<16s}{_number(x, 16):>16s}{_number(y, 16):>16s}"
            second = f"*       {_number(z, 16):>16s}{cd:<16s}{ps:<16s}{seid:<16s}".rstrip()
            out[i] = first + end + second + (end or "\n")
    return "".join(out)


def check_coordinates(path, ids, lines, xyz) -> None:
    """Refuse node cards with NaN, infinite or float32-overflowing coordinates, naming the first by
    its ID and line in the deck. ``ids`` (N,), ``lines`` (N,) 0-based, ``xyz`` (N, 3)."""
    for bad, problem in unreadable_rows(xyz):
        if len(bad) and bad.any():
            i, n = int(np.argmax(bad)), int(bad.sum())
            raise ValueError(f"{Path(path).name}: {n} {'nodes have' if n > 1 else 'node has'} {problem}; the first "
                             f"is node {ids[i]} on line {lines[i] + 1} "
                             f"({', '.join(f'{c:g}' for c in xyz[i])})")


#: The last deck's node table, by its contents' digest: the import, the study and its exports ask for
#: the same deck, and scanning a car-body deck takes seconds (hashing it, milliseconds).
_TABLES = {}


def _table(path):
    """(IDs (N,) int64, coordinates (N, 3) float64, first lines (N,) 0-based) of the deck's node cards."""
    path = Path(path)
    data = deck_bytes(path)
    fmt = FORMATS[path.suffix.lower()]
    key = (fmt, hashlib.blake2b(data, digest_size=16).digest())
    text = data.decode("latin-1")
    if key not in _TABLES:
        nodes = scan_nodes(text, fmt)
        _TABLES.clear()
        _TABLES[key] = (np.array([n.node_id for n in nodes], dtype=np.int64),
                        np.array([n.xyz for n in nodes], dtype=float).reshape(-1, 3),
                        np.array([n.lines[0] for n in nodes], dtype=np.int64))
        for array in _TABLES[key]:
            array.setflags(write=False)          # shared by every caller
    return _TABLES[key]


def node_table(path):
    """The deck's node IDs (N,) int64 and coordinates (N, 3) float64, deck units, as its cards
    write them (the file's own numbers, not a float32 image of them). Read-only arrays."""
    ids, xyz, _ = _table(path)
    return ids, xyz


def node_ids(path, points) -> np.ndarray:
    """The IDs of the deck's nodes, in file order, checked against ``points`` (N, 3): the nodes a
    shell reader returned for the same deck, in the same order.

    Raises
    ------
    ValueError
        The deck's node cards do not match the points (count or coordinates).
    """
    path = Path(path)
    ids, xyz, lines = _table(path)
    check_coordinates(path, ids, lines, xyz)
    P = np.asarray(points, dtype=float)
    size = max(float(np.ptp(P, axis=0).max()) if len(P) else 1.0, 1.0)
    if len(xyz) != len(P) or not np.allclose(xyz, P[:, :3], rtol=0.0, atol=1e-9 * size):
        raise ValueError(f"{path.name}: its node cards do not match the nodes read ({len(xyz)} cards, "
                         f"{len(P)} nodes)")
    return ids.copy()
