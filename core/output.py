"""Output folders the tool may write, and writing them atomically.

A folder given as ``--out`` is written only when it does not exist, is
empty, or holds what this tool wrote there before (recognized by the marker
file :data:`MARKER`, which lists the entries the tool wrote); replacing an
earlier result needs ``overwrite=True``. Refused with a ``ValueError``:
an existing file, a folder holding anything the tool did not write, the
current folder or any folder above it, the home folder and ``/``.

Results are written into a hidden staging folder beside the target and moved
into place only when complete (:class:`staging_folder`); on any exception,
Ctrl-C or a signal the staging folder is removed and the target is left as it
was. Nothing the tool did not write is ever deleted or renamed.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import time
from pathlib import Path

from . import __version__

__all__ = ["MARKER", "check_output", "staging_folder", "is_tool_folder"]

#: Marker file the tool writes into every folder it fills.
MARKER = ".pse_variation.json"
_STAGING_PREFIX = ".pse_staging."
_OLD_PREFIX = ".pse_replaced."


def _read_marker(folder: Path) -> dict | None:
    try:
        data = json.loads((folder / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(data, dict) or data.get("tool") != "pse_variation":
        return None
    entries = data.get("entries")
    if not isinstance(entries, list) or not all(isinstance(e, str) for e in entries):
        return None
    return data


def is_tool_folder(folder) -> bool:
    """True when ``folder`` holds only what this tool wrote (its marker lists every entry,
    recursively for sub-folders that are tool folders themselves)."""
    return not _foreign_entries(Path(folder))


def _foreign_entries(folder: Path) -> list[str]:
    """Entries of ``folder`` this tool did not write (the whole folder if it has no marker)."""
    marker = _read_marker(folder)
    if marker is None:
        return ["(no marker)"]
    listed = set(marker["entries"]) | {MARKER}
    foreign = []
    for p in sorted(folder.iterdir()):
        if p.name in listed:
            continue
        if p.is_dir() and not p.is_symlink() and _read_marker(p) is not None and not _foreign_entries(p):
            continue              # a tool folder inside (e.g. STUDY/fit written by `fit`)
        foreign.append(p.name)
    return foreign


def _protected(target: Path) -> str | None:
    """Why ``target`` may never be an output folder, or None."""
    if target == Path(target.anchor):
        return "the root folder"
    home = Path.home().resolve()
    if target == home:
        return "your home folder"
    cwd = Path.cwd().resolve()
    if target == cwd:
        return "the current folder"
    if target in cwd.parents:
        return "a folder above the current folder"
    return None


def check_output(folder, overwrite: bool = False, option: str = "--out") -> Path:
    """Check that ``folder`` may be written; returns it resolved.

    Raises
    ------
    ValueError
        Naming the reason: a protected folder, an existing file, a folder of
        other files, an earlier result without ``overwrite``, or a parent
        folder that cannot be written.
    """
    target = Path(folder).expanduser().resolve()
    why = _protected(target)
    if why is not None:
        raise ValueError(f"{option} {folder} is {why}: give a new or empty folder for the results")
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise ValueError(f"{option} {folder} is an existing file, not a folder: give a new or empty folder")
        entries = list(target.iterdir())
        if entries:
            foreign = _foreign_entries(target)
            if foreign and foreign != ["(no marker)"]:
                raise ValueError(f"{option} {folder} holds files this tool did not write "
                                 f"({', '.join(foreign[:5])}{' ...' if len(foreign) > 5 else ''}); "
                                 "move them away or give another folder")
            if foreign:
                raise ValueError(f"{option} {folder} is a folder of other files (not written by this tool); "
                                 "give a new or empty folder")
            if not overwrite:
                raise ValueError(f"{option} {folder} holds an earlier result of this tool: "
                                 "add --overwrite to replace it, or give another folder")
    parent = target.parent
    probe = parent
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"cannot create {option} {folder}: {probe} is a file")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"cannot write {option} {folder}: permission denied in {probe}")
    return target


class staging_folder:
    """A hidden folder beside ``target`` that becomes ``target`` on success.

    ``with staging_folder(out, kind="study") as tmp: ...write into tmp...``.
    The target is checked with :func:`check_output` on entry and again before
    it is replaced. On success the tool's marker is written (listing what is
    in the folder) and the folder moved into place: a new target appears whole;
    an empty folder of the user's is filled (it stays their folder); an earlier
    result of the tool is swapped out and then deleted. On any exception (Ctrl-C
    and signals too) the staging folder is removed and the target is left as it was.
    """

    def __init__(self, target, kind: str = "study", overwrite: bool = False, option: str = "--out"):
        self.target = Path(target).expanduser().resolve()
        self.kind, self.overwrite, self.option = kind, bool(overwrite), option

    def __enter__(self) -> Path:
        check_output(self.target, self.overwrite, self.option)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=f"{_STAGING_PREFIX}{self.target.name}.",
                                             dir=self.target.parent))
        except OSError as exc:
            raise ValueError(f"cannot write {self.option} {self.target}: "
                             f"{exc.strerror or exc} in {self.target.parent}") from None
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(self.tmp, 0o777 & ~umask)  # mkdtemp makes it private; the results are not
        return self.tmp

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self._commit()
        finally:
            if self.tmp.exists():
                shutil.rmtree(self.tmp, ignore_errors=True)
        return False

    def _commit(self) -> None:
        entries = sorted(p.name for p in self.tmp.iterdir() if p.name != MARKER)
        marker = {"tool": "pse_variation", "version": __version__, "kind": self.kind,
                  "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "entries": entries}
        (self.tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
        check_output(self.target, self.overwrite, self.option)   # it may have changed meanwhile
        target = self.target
        if not target.exists():
            os.replace(self.tmp, target)
            return
        if not any(target.iterdir()):
            # The user's own empty folder is kept (its owner, mode, attributes): the results move
            # into it, the marker last, and on any failure what was moved in is taken out again.
            moved = []
            try:
                for p in sorted(self.tmp.iterdir(), key=lambda p: p.name == MARKER):
                    os.replace(p, target / p.name)
                    moved.append(target / p.name)
            except BaseException:
                for p in moved:
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
                raise
            return
        # An earlier result of the tool (checked above): swap, then delete the old one.
        old = Path(tempfile.mkdtemp(prefix=f"{_OLD_PREFIX}{target.name}.", dir=target.parent))
        os.rmdir(old)
        os.replace(target, old)
        try:
            os.replace(self.tmp, target)
        except BaseException:
            os.replace(old, target)
            raise
        shutil.rmtree(old, ignore_errors=True)
