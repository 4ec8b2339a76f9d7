"""Which process a temporary folder belongs to, and whether that process is gone.

A run that is killed hard (the kernel's out-of-memory killer, ``kill -9``, a power cut) runs no
clean-up, so its staging and temporary folders stay behind. Each such folder carries an *owner
token* -- the machine, the process ID and the process's start time -- so that a later run can tell
a folder whose process no longer exists (removed, and said so) from one of a run still under way on
this machine or on another one sharing the folder (kept). The start time guards against a PID that
the system has given to a new process since.

This module imports nothing of the package, so a launcher can load it by path before anything else.
"""

from __future__ import annotations

import hashlib
import os
import re
import socket

__all__ = ["token", "is_gone", "parse"]

_TOKEN = re.compile(r"^([0-9a-f]{8})-([0-9]+)-([0-9]+)$")


def _host() -> str:
    """A short, file-name-safe digest of this machine's name."""
    return hashlib.sha1(socket.gethostname().encode("utf-8", "replace")).hexdigest()[:8]


def _start_time(pid: int) -> int:
    """The process's start time in clock ticks since boot (Linux ``/proc``), 0 where unknown."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            stat = fh.read().decode("ascii", "replace")
    except OSError:
        return 0
    # The command name (field 2) is in parentheses and may hold spaces: count from its end.
    fields = stat[stat.rfind(")") + 2:].split()
    try:
        return int(fields[19])              # field 22 of stat(5), the 20th after the name
    except (IndexError, ValueError):
        return 0


def token(pid: int | None = None) -> str:
    """``HOST-PID-START`` of this process (or of ``pid``): letters, digits and dashes only."""
    pid = os.getpid() if pid is None else int(pid)
    return f"{_host()}-{pid}-{_start_time(pid)}"


def parse(text: str):
    """``(host, pid, start)`` of a token, or None when ``text`` is not one."""
    m = _TOKEN.match(text or "")
    return None if m is None else (m.group(1), int(m.group(2)), int(m.group(3)))


def is_gone(text: str) -> bool:
    """True only when the token names a process of *this* machine that no longer exists (or whose
    PID now belongs to a process started later). A token of another machine, or one that cannot be
    read, is never gone: its folder is kept."""
    owner = parse(text)
    if owner is None or owner[0] != _host():
        return False
    host, pid, start = owner
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:
        pass                                 # alive, another user's
    except OSError:
        return False
    now = _start_time(pid)
    return bool(start and now and now != start)
