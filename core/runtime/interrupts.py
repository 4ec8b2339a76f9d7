"""SIGINT and SIGTERM as an orderly stop of a command-line job.

Inside :func:`handled`, both signals raise ``KeyboardInterrupt`` in the main
thread, so every ``finally`` / ``with`` block runs (staging folders and
temporary files are removed); a second signal during that clean-up is
ignored. :func:`exit_code` then gives the conventional status, 128 + the
signal number: 130 for SIGINT (Ctrl-C), 143 for SIGTERM.

This module imports nothing of the package, so a launcher can load it by
path before anything else.
"""

from __future__ import annotations

import signal
from contextlib import contextmanager

__all__ = ["handled", "exit_code", "received", "ignore_further"]

_received: list[int] = []


def _handler(signum, frame):
    if _received:
        return                      # already stopping: let the clean-up finish
    _received.append(signum)
    raise KeyboardInterrupt


def install() -> None:
    """Route SIGINT and SIGTERM to :func:`_handler` (main thread only)."""
    signal.signal(signal.SIGINT, _handler)
    signal.signal(signal.SIGTERM, _handler)


def ignore_further() -> None:
    """Ignore both signals from now on (while cleaning up before exit)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


@contextmanager
def handled():
    """Within the block, SIGINT / SIGTERM raise KeyboardInterrupt; restored after."""
    old = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    install()
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old[0])
        signal.signal(signal.SIGTERM, old[1])


def received() -> int | None:
    """The signal that stopped the job (None: a plain KeyboardInterrupt counts as SIGINT)."""
    return _received[0] if _received else None


def exit_code() -> int:
    """128 + the signal number: 130 (SIGINT) or 143 (SIGTERM)."""
    return 128 + (received() or int(signal.SIGINT))


def name() -> str:
    return signal.Signals(received() or signal.SIGINT).name
