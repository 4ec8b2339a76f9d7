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

A run killed hard (out of memory, ``kill -9``) cannot remove its staging folder.
Each staging folder's name carries its process's owner token
(:mod:`core.runtime.owners`), so the next run into the same parent folder removes
those whose process no longer exists, and says so.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from ..runtime import owners
from ..version import __version__

__all__ = ["MARKER", "check_output", "staging_folder", "is_tool_folder", "written_files", "remove_stale"]

#: Marker file the tool writes into every folder it fills.
MARKER = ".pse_variation.json"
_STAGING_PREFIX = ".pse_staging."
_OLD_PREFIX = ".pse_replaced."
#: Characters of the target's name kept in a staging folder's name (the rest is the owner token).
_NAME_KEPT = 80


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
    files = data.get("files")
    if files is not None and (not isinstance(files, list) or not all(isinstance(f, str) for f in files)):
        return None
    return data


def written_files(folder: Path) -> list[str]:
    """Every file and folder below ``folder`` (the marker aside), as sorted relative POSIX paths.

    This is what a marker lists: a folder's contents are listed as well as the folder itself,
    so that a file the user later puts into a sub-folder the tool wrote is seen as theirs.
    Symbolic links are listed as themselves and never followed.
    """
    out = []
    for root, dirs, files in os.walk(folder, followlinks=False):
        rel = Path(root).relative_to(folder)
        for name in dirs + files:
            if rel == Path(".") and name == MARKER:
                continue
            out.append((rel / name).as_posix())
    return sorted(out)


def is_tool_folder(folder) -> bool:
    """True when ``folder`` holds only what this tool wrote (its marker lists every file at every
    depth; a sub-folder with a complete marker of its own, e.g. ``STUDY/fit``, counts as the tool's)."""
    return not _foreign_entries(Path(folder))


def _foreign_entries(folder: Path) -> list[str]:
    """Paths below ``folder`` this tool did not write (``["(no marker)"]`` if it has no marker)."""
    marker = _read_marker(folder)
    if marker is None:
        return ["(no marker)"]
    files = marker.get("files")
    if files is None:
        return _foreign_in_old_marker(folder, marker)
    listed = set(files)
    foreign = []

    def visit(sub: Path, rel: str) -> None:
        for p in sorted(sub.iterdir()):
            name = f"{rel}{p.name}"
            if not rel and p.name == MARKER:
                continue
            nested = p.is_dir() and not p.is_symlink()
            if name in listed:
                if nested:
                    visit(p, name + "/")
                continue
            if nested and _read_marker(p) is not None and not _foreign_entries(p):
                continue          # a tool folder inside (e.g. STUDY/fit written by `fit`)
            foreign.append(name + ("/" if nested else ""))

    visit(folder, "")
    return foreign


def _foreign_in_old_marker(folder: Path, marker: dict) -> list[str]:
    """A marker that lists top-level names only (written by an earlier version): its files are the
    tool's, but what is inside its sub-folders cannot be told apart from a user's files."""
    listed = set(marker["entries"])
    foreign = []
    for p in sorted(folder.iterdir()):
        if p.name == MARKER:
            continue
        nested = p.is_dir() and not p.is_symlink()
        if nested and _read_marker(p) is not None and not _foreign_entries(p):
            continue
        if p.name in listed and not nested:
            continue
        if p.name in listed and not any(p.iterdir()):
            continue
        foreign.append(p.name + ("/ (its contents are not listed: written by an earlier version)"
                                 if p.name in listed else "/" if nested else ""))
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


def check_output(folder, overwrite: bool = False, option: str = "--out", inputs=()) -> Path:
    """Check that ``folder`` may be written; returns it resolved.

    Parameters
    ----------
    inputs : iterable of path-like
        What the command reads (a study folder, a preset, a mesh or scan file): the output may be
        none of them and hold none of them, so that replacing it can never destroy its own input.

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
    _check_not_an_input(target, folder, option, inputs)
    if target.exists() or target.is_symlink():
        if not target.is_dir() or target.is_symlink():
            raise ValueError(f"{option} {folder} is an existing file, not a folder: give a new or empty folder")
        entries = list(target.iterdir())
        if not entries and not os.access(target, os.W_OK | os.X_OK):
            raise ValueError(f"cannot write {option} {folder}: it is an empty folder you may not write to")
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


def _check_not_an_input(target: Path, folder, option: str, inputs) -> None:
    """The output may not be an input, hold one, or be part of an input folder (a study it reads):
    inside a study only a folder of its own directly in it (``STUDY/fit``), never one the study
    holds (``STUDY/ccx``) nor one deeper down."""
    for item in inputs:
        if item is None:
            continue
        source = Path(item).expanduser().resolve()
        if source == target or target in source.parents:
            what = "is" if source == target else "holds"
            raise ValueError(f"{option} {folder} {what} the input {item}: a command never writes over "
                             "what it reads; give another folder for the results")
        if source.is_dir() and source in target.parents:
            marker = _read_marker(source) or {}
            if target.parent != source or target.name in marker.get("entries", ()):
                raise ValueError(f"{option} {folder} lies inside the input {item}, in a part of it: a command "
                                 "never writes into what it reads; give a folder outside it (or a new one "
                                 "directly in it) for the results")


@contextlib.contextmanager
def _commit_lock(parent: Path):
    """Hold an exclusive lock on the folder ``parent`` itself (``flock`` on its descriptor: nothing is
    written), so that two runs committing into it at once take turns; the second then finds the
    first's result and replaces it only with --overwrite. Where folders cannot be locked (Windows),
    commits are not serialized."""
    try:
        import fcntl
        fd = os.open(parent, os.O_RDONLY)
    except (ImportError, OSError):
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)                       # closing releases the lock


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

    def __init__(self, target, kind: str = "study", overwrite: bool = False, option: str = "--out",
                 inputs=(), notify=None):
        self.target = Path(target).expanduser().resolve()
        self.kind, self.overwrite, self.option = kind, bool(overwrite), option
        self.inputs = tuple(inputs)
        self.notify = notify if notify is not None else _note
        #: Folders left by runs that were killed, removed on entry.
        self.removed: list[Path] = []

    def __enter__(self) -> Path:
        # Under the commit lock: another run's swap between reading the marker and listing the
        # folder would otherwise show its new files as the user's.
        with _commit_lock(self.target.parent):
            check_output(self.target, self.overwrite, self.option, self.inputs)
            self.removed = remove_stale(self.target.parent, self.notify)
        try:
            self.target.parent.mkdir(parents=True, exist_ok=True)
            self.tmp = Path(tempfile.mkdtemp(prefix=_owned_prefix(_STAGING_PREFIX, self.target.name),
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
        with _commit_lock(self.target.parent):        # one commit at a time into a folder's parent
            self._commit_locked()

    def _commit_locked(self) -> None:
        entries = sorted(p.name for p in self.tmp.iterdir() if p.name != MARKER)
        marker = {"tool": "pse_variation", "version": __version__, "kind": self.kind,
                  "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "entries": entries,
                  "files": written_files(self.tmp)}
        (self.tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
        check_output(self.target, self.overwrite, self.option, self.inputs)   # it may have changed meanwhile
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
            except BaseException as exc:
                for p in moved:
                    shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
                if isinstance(exc, OSError) and exc.errno != errno.ENOSPC:    # named by --out, not staging
                    raise ValueError(f"cannot write {self.option} {target}: {exc.strerror or exc}") from None
                raise
            return
        # An earlier result of the tool (checked above): swap, then delete the old one.
        old = Path(tempfile.mkdtemp(prefix=_owned_prefix(_OLD_PREFIX, target.name), dir=target.parent))
        os.rmdir(old)
        os.replace(target, old)
        try:
            os.replace(self.tmp, target)
        except BaseException:
            os.replace(old, target)
            raise
        shutil.rmtree(old, ignore_errors=True)


def _owned_prefix(prefix: str, name: str) -> str:
    """``.pse_staging.<name>.<owner token>.``: the folder says whose it is (the random part follows)."""
    return f"{prefix}{name[:_NAME_KEPT]}.{owners.token()}."


def _note(text: str) -> None:
    print(f"note: {text}", file=sys.stderr, flush=True)


def remove_stale(parent, notify=None) -> list:
    """Remove the staging and swapped-out folders in ``parent`` whose run was killed (its process no
    longer exists on this machine), telling ``notify(text)`` of each; returns their paths. Folders of
    runs still under way, of other machines, and anything not named as this tool names them, are
    kept. Call it under the commit lock (a live run's swap is then never half-way)."""
    parent = Path(parent)
    removed = []
    try:
        entries = list(parent.iterdir())
    except OSError:
        return removed
    for p in entries:
        if not p.name.startswith((_STAGING_PREFIX, _OLD_PREFIX)) or not p.is_dir() or p.is_symlink():
            continue
        parts = p.name.rsplit(".", 2)
        if len(parts) != 3 or not owners.is_gone(parts[1]):
            continue
        shutil.rmtree(p, ignore_errors=True)
        if not p.exists():
            removed.append(p)
            pid = owners.parse(parts[1])[1]
            (notify or _note)(f"removed {p.name} in {parent}: a folder left by an earlier run that was stopped "
                              f"before it could clean up (process {pid}, which no longer exists)")
    return removed
