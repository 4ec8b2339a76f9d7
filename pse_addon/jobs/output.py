"""What the command line prints: one line per phase, progress bars on long phases, ``--quiet``
for scripts (warnings, errors and the result stay)."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

from ... import core

EXIT_OK, EXIT_INTERNAL, EXIT_USAGE = 0, 1, 2


#: Command-line output: "quiet" keeps warnings, errors and the result (set by main for this process);
#: "blender_log", where Blender's own output goes in this process (set by cli.py), or None.
OUTPUT = {"quiet": False, "blender_log": None}


def keep_blender_log(folder: Path) -> None:
    """A copy of Blender's own output so far (its render log, warnings, the save) as ``folder/blender.log``,
    so that what went wrong can be read after the run."""
    log = OUTPUT["blender_log"]
    if log is not None and Path(log).is_file():
        sys.stdout.flush()
        sys.stderr.flush()
        shutil.copyfile(log, Path(folder) / "blender.log")


def say(text: str, result: bool = False) -> None:
    """One line of the command line's output (dropped with --quiet unless it is a result or a warning).
    A signal whose stop Blender swallowed is raised again here."""
    core.runtime.interrupts.check()
    if OUTPUT["quiet"] and not result and not text.startswith(("warning", "note")):
        return
    print(text, flush=True)


def shown(path) -> str:
    """A folder the command line names: relative to the working folder where it lies inside it
    (as a user types it), else absolute; one convention for every subcommand."""
    target = Path(path).resolve()
    try:
        return os.fspath(target.relative_to(Path.cwd().resolve()))
    except ValueError:
        return os.fspath(target)


class Bar:
    """A progress line for a long phase: redrawn in place on a terminal, a few lines otherwise."""

    def __init__(self, label, total):
        self.label, self.total, self.t0, self.next = label, max(1, int(total)), time.perf_counter(), 0.5
        self.tty = sys.stdout.isatty() and not OUTPUT["quiet"]

    def __call__(self, done, total=None):
        frac = done / self.total
        elapsed = time.perf_counter() - self.t0
        if self.tty:
            bar = "#" * int(24 * frac)
            end = "\n" if done >= self.total else ""
            sys.stdout.write(f"\r  {self.label} [{bar:<24}] {done}/{self.total} ({elapsed:.1f} s){end}")
            sys.stdout.flush()
        elif done == 0 or done >= self.total or frac >= self.next:
            say(f"  {self.label} {done}/{self.total} ({elapsed:.1f} s)")
            if done:
                self.next = 1.01 if frac >= 0.5 else 0.5
