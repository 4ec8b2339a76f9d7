"""SIGINT, SIGTERM and SIGHUP (a closed terminal) as an orderly stop of a command-line job.

Inside :func:`handled`, these signals raise ``KeyboardInterrupt`` in the main
thread, so every ``finally`` / ``with`` block runs (staging folders and
temporary files are removed); a second signal during that clean-up is
ignored. :func:`exit_code` then gives the conventional status, 128 + the
signal number: 130 for SIGINT (Ctrl-C), 143 for SIGTERM, 129 for SIGHUP.
While Blender starts (:func:`deferred`) the signals are held back and
delivered once it has: a signal then can neither be swallowed by Blender's
start-up nor crash it.

This module imports nothing of the package, so a launcher can load it by
path before anything else.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

__all__ = ["handled", "deferred", "check", "adopt", "exit_code", "received", "ignore_further", "SIGNALS"]

#: The signals that stop a job (SIGHUP where the platform has it).
SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))

_received: list[int] = []
_stopping: list[bool] = []


def check() -> None:
    """Raise KeyboardInterrupt again where a signal was received but its KeyboardInterrupt was
    swallowed (raised inside a Blender handler, which reports and goes on). Called where our own code
    runs often (each line a job prints), so such a signal still stops the job soon after."""
    if _received and not _stopping:
        raise KeyboardInterrupt


def _handler(signum, frame):
    if _received:
        return                      # already stopping: let the clean-up finish
    _received.append(signum)
    raise KeyboardInterrupt


def adopt(other) -> None:
    """Share this module's record of signals with ``other``, another instance of this module (a
    launcher loads one by path before the package exists; the package imports its own), so that
    :func:`check` in either sees a signal the other's handler received."""
    other._received = _received
    other._stopping = _stopping


def install() -> None:
    """Route the signals of :data:`SIGNALS` to :func:`_handler` (main thread only)."""
    for sig in SIGNALS:
        signal.signal(sig, _handler)


def ignore_further() -> None:
    """Ignore the signals from now on (while cleaning up before exit)."""
    _stopping.append(True)
    for sig in SIGNALS:
        signal.signal(sig, signal.SIG_IGN)


@contextmanager
def handled():
    """Within the block, the signals raise KeyboardInterrupt; restored after."""
    old = [signal.getsignal(sig) for sig in SIGNALS]
    install()
    try:
        yield
    finally:
        for sig, handler in zip(SIGNALS, old):
            signal.signal(sig, handler)


@contextmanager
def deferred():
    """Within the block the signals wait (blocked); at its end :func:`install` routes them again
    and any that arrived meanwhile is delivered, raising KeyboardInterrupt there. For work that
    must not be interrupted halfway, such as Blender's own start (where Python code of ours is not
    in control, and a signal could be swallowed or crash it). Where signals cannot be blocked
    (Windows), the block runs as it is."""
    block = getattr(signal, "pthread_sigmask", None)
    if block is None:
        yield
        return
    block(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        install()                          # Blender may have set handlers of its own
        block(signal.SIG_UNBLOCK, SIGNALS)


def received() -> int | None:
    """The signal that stopped the job (None: a plain KeyboardInterrupt counts as SIGINT)."""
    return _received[0] if _received else None


def exit_code() -> int:
    """128 + the signal number: 130 (SIGINT), 143 (SIGTERM) or 129 (SIGHUP)."""
    return 128 + (received() or int(signal.SIGINT))


def name() -> str:
    return signal.Signals(received() or signal.SIGINT).name
