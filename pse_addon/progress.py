"""What a long computation shows while it runs: the window manager's progress bar, and in
background mode (the command line) one line per phase as it starts, a detail line every few
seconds, each note as it arises, and at the end each phase's own time.

The engine reports ``progress(phase, fraction, detail)``; the phase :data:`NOTE` carries a note
(``detail``) instead, printed at once rather than after the result.
"""

from __future__ import annotations

import time

import bpy

from .. import core

__all__ = ["Progress", "NOTE", "note_label"]

#: The phase name under which the engine hands over a note as it arises.
NOTE = "note"


def note_label(text: str) -> str:
    """``warning`` for a note that says the study may be wrong, else ``note``."""
    return "warning" if "implausible" in text or text.startswith("design warning") else "note"


class Progress:
    """Progress of one computation (``context`` None: no window manager, the command line)."""

    def __init__(self, context, echo=None, every=3.0, say=None):
        self.wm = context.window_manager if context is not None else None
        self.say = say           # prints a note (the command line's, which keeps them with --quiet)
        self.echo = bpy.app.background if echo is None else echo
        self.every = every
        self.phase = None
        self.t0 = self.started = self.last = time.perf_counter()
        self.times = {}          # phase -> its own seconds, in the order the phases ran
        self.told = []           # notes printed as they arose
        if self.wm is not None:
            self.wm.progress_begin(0, 100)

    def __call__(self, phase, fraction, detail=None):
        core.runtime.interrupts.check()                 # a signal whose stop Blender swallowed
        if phase == NOTE:
            self.note(detail)
            return
        if self.wm is not None:
            self.wm.progress_update(int(100 * fraction))
        now = time.perf_counter()
        if phase != self.phase:
            self.begin(phase, detail)
        elif self.echo and now - self.last >= self.every:
            self.last = now
            what = detail or (f"{100 * fraction:.0f} %" if fraction else "working")
            print(f"    {what} ({now - self.started:.1f} s into {phase})", flush=True)

    def begin(self, phase, detail=None, show=True) -> None:
        """A new phase: the last one's own time is kept; ``show``: print its line."""
        now = time.perf_counter()
        self._close(now)
        self.phase, self.started, self.last = phase, now, now
        if self.echo and show:
            print(f"  {phase}" + (f": {detail}" if detail else ""), flush=True)

    def note(self, text) -> None:
        """Print a note now (once), so it stands beside the phase it arose in."""
        if not text or text in self.told:
            return
        self.told.append(text)
        if self.say is not None:
            self.say(f"{note_label(text)}: {text}")
        elif self.echo:
            print(f"{note_label(text)}: {text}", flush=True)

    def _close(self, now) -> None:
        if self.phase is not None:
            self.times[self.phase] = self.times.get(self.phase, 0.0) + now - self.started
            self.started = now

    def timeline(self, since=None) -> str:
        """Each phase's own time and their sum, which is the time since ``since`` (a
        ``time.perf_counter()``; default the start of this progress): what ran before the first
        phase is the first item."""
        now = time.perf_counter()
        self._close(now)
        self.phase = None
        start = self.t0 if since is None else since
        items = ([("setup", self.t0 - start)] if self.t0 > start else []) + list(self.times.items())
        return ", ".join(f"{name} {seconds:.1f} s" for name, seconds in items) + f"; {now - start:.1f} s in all"

    def end(self):
        if self.wm is not None:
            self.wm.progress_end()
