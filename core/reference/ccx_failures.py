"""A CalculiX run that failed: its decks and messages kept where the user can open them, and the
failure said in the user's terms.

The decks the tool writes renumber the user's nodes and elements (one model of every part, extra
handle nodes), so a number CalculiX names ("element 7665") means nothing to the user by itself.
:func:`keep_failure` copies every deck and CalculiX's ``.log``, ``.sta``, ``.dat`` and ``.cvg`` of
the failed runs into a folder of their own with a short ``README.md`` of what each run was, and
makes the message: CalculiX's first ``*ERROR`` line, the deck line it names (number and text), and
each model node or element it names as the part, vertex or face and the user's own ID behind it
(``locate``). The folder lies outside any output folder, which stays exactly as it was: beside it
as ``<out>.ccx-failed-N`` (:func:`failure_folder`), or where the user asked.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from .ccx_runs import CalculixError, first_errors

__all__ = ["failure_folder", "keep_failure", "CalculixFailure"]

#: CalculiX's files of a run worth keeping (its results, if any, are partial).
KEPT = (".inp", ".log", ".sta", ".dat", ".cvg")
_NAMED = re.compile(r"\b(element|node)\s+(\d+)", re.IGNORECASE)


class CalculixFailure(CalculixError):
    """A failed CalculiX run whose decks and messages were kept in ``folder``."""

    def __init__(self, message: str, folder: Path | None):
        super().__init__(message)
        self.folder = folder


def failure_folder(out) -> Path:
    """A new folder beside ``out``: ``<out>.ccx-failed-1``, ``-2``, ... (the first that does not exist)."""
    out = Path(out).expanduser().resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    n = 1
    while True:
        path = out.with_name(f"{out.name}.ccx-failed-{n}")
        try:
            path.mkdir()
            return path
        except FileExistsError:
            n += 1


def keep_failure(exc: CalculixError, folder: Path, jobs, keep_in, about=None, locate=None) -> CalculixError:
    """The failure ``exc`` of the runs ``jobs`` in ``folder``, with its files kept.

    Parameters
    ----------
    keep_in : callable () -> Path, path, or None
        Where to keep the files: a function giving a new folder (called only now), a folder, or
        None (nothing is kept; the message still names the deck line and the numbers).
    about : dict job -> str, optional
        What each run was, for the README.
    locate : callable (kind, number) -> str or None, optional
        A model ``"node"`` or ``"element"`` number in the user's terms.

    Returns
    -------
    CalculixFailure
        To be raised by the caller.
    """
    folder = Path(folder)
    logs = {job: _read(folder / f"{job}.log") for job in jobs}
    failed = next((job for job in jobs if "*ERROR" in logs[job]), None)
    lines = [str(exc)]
    if failed is not None:
        lines += _explain(logs[failed], _read(folder / f"{failed}.inp").splitlines(), failed, locate)
    dest = None
    if keep_in is not None:
        dest = Path(keep_in() if callable(keep_in) else keep_in)
        dest.mkdir(parents=True, exist_ok=True)
        for job in jobs:
            for ext in KEPT:
                if (folder / f"{job}{ext}").exists():
                    shutil.copy2(folder / f"{job}{ext}", dest / f"{job}{ext}")
        (dest / "README.md").write_text(_readme(jobs, about or {}, logs, failed, lines), encoding="utf-8")
        lines.append(f"the decks and CalculiX's messages are kept in {dest}")
    return CalculixFailure("; ".join(lines), dest)


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""


def _explain(log: str, deck: list, job: str, locate) -> list:
    """The deck line CalculiX's card image names, and the model numbers it names, in words."""
    out = []
    rows = log.splitlines()
    for i, row in enumerate(rows):
        if "Card image:" in row and i + 1 < len(rows):
            card = rows[i + 1].strip()
            at = _find_card(deck, card)
            if at is not None:
                out.append(f"the card is line {at + 1} of {job}.inp: {deck[at].strip()}")
                out += _card_numbers(deck, at, locate)
            break
    if locate is not None:
        seen = set()
        for row in rows:
            if "*ERROR" not in row:
                continue
            for kind, number in _NAMED.findall(row):
                key = (kind.lower(), int(number))
                where = None if key in seen else locate(*key)
                seen.add(key)
                if where:
                    out.append(f"{kind.lower()} {number} of the model is {where}")
    return out


#: Where a card of each keyword names model nodes (field indices; an element card: the rest).
_NODE_FIELDS = {"*EQUATION": slice(0, None, 3), "*BOUNDARY": slice(0, 1), "*CLOAD": slice(0, 1),
                "*NODE": slice(0, 1)}


def _card_numbers(deck: list, at: int, locate) -> list:
    """The model nodes (and element) a deck card names, in the user's terms."""
    if locate is None:
        return []
    keyword = next((ln.split(",")[0].strip().upper() for ln in reversed(deck[:at]) if ln.startswith("*")), "")
    fields = [f.strip() for f in deck[at].split(",")]
    named = []
    if keyword == "*ELEMENT":
        named = [("element", fields[0])] + [("node", f) for f in fields[1:]]
    elif keyword in _NODE_FIELDS:
        named = [("node", f) for f in fields[_NODE_FIELDS[keyword]]]
    out = []
    for kind, text in named:
        where = locate(kind, int(text)) if text.isdigit() else None
        if where:
            out.append(f"{kind} {text} of the model is {where}")
    return out


def _find_card(deck: list, card: str):
    """The line of ``deck`` that CalculiX echoed as ``card`` (upper case, blanks removed)."""
    want = card.replace(" ", "").upper()
    for i, line in enumerate(deck):
        if line.replace(" ", "").upper() == want:
            return i
    return None


def _readme(jobs, about: dict, logs: dict, failed, lines) -> str:
    text = ["# CalculiX runs that failed", "", "PSE Variation kept these files of a CalculiX run that failed; "
            "nothing of the study was written.", "", "; ".join(lines[:1]), ""]
    for job in jobs:
        errors = first_errors(logs[job])
        state = "failed: " + errors[0] if errors else ("failed" if job == failed else "no error")
        text += [f"- `{job}.inp`: {about.get(job, 'a CalculiX deck')} ({state})"]
    text += ["", "Each `.inp` is the deck as the tool wrote it, `.log` what `ccx` printed, `.sta` / `.dat` / "
             "`.cvg` its status, printed results and convergence. Run `ccx -i <job>` in this folder to repeat "
             "a run.", ""]
    return "\n".join(text)
