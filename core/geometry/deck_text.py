"""An Abaqus / CalculiX deck as one text: its ``*INCLUDE`` files inlined where they stand, with
each line's origin (file and line) kept, so that every message names the file and line the user
wrote, and an exported deck stands on its own.

``*INCLUDE, INPUT=name`` is relative to the folder of the file that includes it; a missing file,
or one that includes itself (directly or through others), is refused naming the including line.
Decks are handled as bytes decoded as Latin-1 (one character per byte): a round trip is exact
whatever the encoding and line endings.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["FlatDeck", "flatten", "keyword"]

_INCLUDE = re.compile(r"^\*\s*INCLUDE\b", re.IGNORECASE)


@dataclass
class FlatDeck:
    """The deck's lines (with their line endings), every include inlined, and for each line its
    file and 1-based line number there."""

    path: Path
    lines: list
    origins: list              # (file name, line) per line
    includes: list             # the included files, in the order they were read

    @property
    def text(self) -> str:
        return "".join(self.lines)

    def where(self, index: int) -> str:
        """``line 12`` of the deck itself, or ``line 3 of sub.inp`` of an included file (0-based index)."""
        name, line = self.origins[index]
        return f"line {line}" if name == self.path.name else f"line {line} of {name}"


def keyword(line: str) -> tuple:
    """A keyword line's name (upper case, blanks removed: ``*SHELLSECTION``) and its parameters
    (upper-case keys, blanks removed; values as written, quotes removed)."""
    parts = line.strip().split(",")
    name = parts[0].replace(" ", "").upper()
    params = {}
    for p in parts[1:]:
        key, _, value = p.partition("=")
        key = key.replace(" ", "").upper()
        if key:
            params[key] = value.strip().strip('"').strip("'")
    return name, params


def flatten(path) -> FlatDeck:
    """Read ``path`` with its includes inlined.

    Raises
    ------
    ValueError
        An include that is missing or includes itself, named by the including file and line.
    """
    path = Path(path)
    deck = FlatDeck(path, [], [], [])
    _read(path, deck, (path.resolve(),))
    return deck


def _read(path: Path, deck: FlatDeck, chain: tuple) -> None:
    text = path.read_bytes().decode("latin-1")
    for n, line in enumerate(text.splitlines(keepends=True), start=1):
        stripped = line.strip()
        if not _INCLUDE.match(stripped):
            deck.lines.append(line)
            deck.origins.append((path.name, n))
            continue
        _, params = keyword(stripped)
        name = params.get("INPUT")
        where = f"{path.name}, line {n}"
        if not name:
            raise ValueError(f"{where}: *INCLUDE without INPUT=file")
        target = Path(name) if Path(name).is_absolute() else path.parent / name
        if not target.is_file():
            raise ValueError(f"{where}: *INCLUDE, INPUT={name}: {target} not found")
        if target.resolve() in chain:
            raise ValueError(f"{where}: *INCLUDE, INPUT={name} includes a file that includes it "
                             f"({' -> '.join(p.name for p in chain + (target.resolve(),))})")
        deck.includes.append(target)
        _read(target, deck, chain + (target.resolve(),))
        if deck.lines and not deck.lines[-1].endswith(("\n", "\r")):
            deck.lines[-1] += "\n"              # an included file without a final line ending
