"""Running CalculiX (``ccx``) jobs and reading their displacements.

Jobs run as child processes that the calling (main) thread waits on by polling, never from worker
threads: SIGINT, SIGTERM and SIGHUP then raise ``KeyboardInterrupt`` in the caller at once
(:mod:`core.runtime.interrupts`), and every job's process group is killed before the exception
goes on, so a hanging ccx stops with the job and its temporary folder can be removed. Several jobs
run side by side (one thread each), which is how an assembly's two ``*GREEN`` runs share the cores.

Each job's output goes to ``<job>.log`` in its folder. A failure is a :class:`CalculixError`
saying what happened in CalculiX's terms: its first ``*ERROR`` lines, the exit code, the signal
that stopped it, or the results file it did not write.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np

__all__ = ["CalculixError", "run_jobs", "run_job", "read_frd", "read_results"]

#: Seconds between two looks at the running jobs (a signal interrupts the wait at once).
POLL = 0.05


class CalculixError(ValueError):
    """ccx is missing, failed, or the model is singular (the message says which)."""


def run_job(ccx, folder: Path, job: str, progress=None, threads=None) -> str:
    """Run ccx on ``folder/job.inp`` with ``threads`` (default: OMP_NUM_THREADS, else every core);
    returns its output. ``progress(text)`` hears each step ccx starts."""
    return run_jobs(ccx, folder, [job], progress, threads)[job]


def run_jobs(ccx, folder: Path, jobs, progress=None, threads=None) -> dict:
    """Run ccx on each ``folder/<job>.inp`` side by side; returns ``{job: output}``.

    Raises
    ------
    CalculixError
        The first job that failed (the others are stopped), in CalculiX's words.
    KeyboardInterrupt
        A signal while waiting: every job's process group is killed first.
    """
    from ..runtime.threads import solver_threads
    folder = Path(folder)
    env = {**os.environ, "OMP_NUM_THREADS": solver_threads(threads)}
    running = {}
    try:
        for job in jobs:
            with open(folder / f"{job}.log", "wb") as log:
                running[job] = subprocess.Popen([ccx, "-i", job], cwd=folder, stdout=log, stderr=subprocess.STDOUT,
                                                stdin=subprocess.DEVNULL, env=env, **_own_group())
        stopped = _wait(running, folder, progress)
    except BaseException:
        _kill(running.values())
        raise
    outputs = {job: (folder / f"{job}.log").read_text(encoding="utf-8", errors="replace") for job in jobs}
    for job in sorted(jobs, key=lambda j: j in stopped):      # the failure itself before the jobs it stopped
        _check(job, running[job].returncode, outputs[job])
    return outputs


def _own_group() -> dict:
    """Popen arguments that give the job a process group of its own (POSIX), so that killing it
    kills whatever ccx started too (a wrapper script's solver)."""
    return {"process_group": 0} if os.name == "posix" else {}


def _wait(running: dict, folder: Path, progress) -> set:
    """Wait until every job has ended, or one failed (the others are then stopped: returned)."""
    seen = {job: 0 for job in running}
    while True:
        alive = {job for job, proc in running.items() if proc.poll() is None}
        if progress is not None:
            for job in running:
                seen[job] = _tell_steps(folder / f"{job}.log", seen[job], progress)
        failed = [job for job, proc in running.items() if proc.returncode not in (None, 0)]
        if failed and alive:
            _kill(running.values())
            return alive
        if not alive:
            return set()
        time.sleep(POLL)


def _tell_steps(log: Path, offset: int, progress) -> int:
    """Pass on the ``STEP n`` lines ccx wrote since ``offset``; returns the new offset."""
    try:
        with open(log, "rb") as fh:
            fh.seek(offset)
            text = fh.read()
    except OSError:
        return offset
    end = text.rfind(b"\n") + 1
    for line in text[:end].decode("utf-8", "replace").splitlines():
        if line.strip().startswith("STEP"):
            progress(f"ccx {' '.join(line.split()).lower()}")
    return offset + end


def _kill(procs) -> None:
    for proc in procs:
        if proc.poll() is not None:
            continue
        try:
            if os.name == "posix":
                os.killpg(proc.pid, signal.SIGKILL)
            else:
                proc.kill()
        except (ProcessLookupError, PermissionError):
            proc.kill()
    for proc in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:     # pragma: no cover - a process that outlives SIGKILL
            pass


def first_errors(out: str) -> list:
    """CalculiX's ``*ERROR`` lines, each with the card it echoes where it ends in ``Card image:``."""
    rows = out.splitlines()
    errors = []
    for i, row in enumerate(rows):
        if "*ERROR" in row:
            text = row.strip()
            if text.endswith("Card image:") and i + 1 < len(rows):
                text += " " + rows[i + 1].strip()
            errors.append(text)
    return errors


def _check(job: str, code: int, out: str) -> None:
    errors = first_errors(out)
    if code is not None and code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "unknown"
        raise CalculixError(f"CalculiX was stopped by signal {-code} ({name}) while solving {job}.inp")
    if code != 0 or errors:
        tail = out.strip().splitlines()
        text = errors[0] if errors else ("no *ERROR line; its last line: " + tail[-1].strip() if tail else "no output")
        if any(k in out.lower() for k in ("singular", "zero pivot", "not positive definite")):
            raise CalculixError(f"CalculiX: the model is singular (the fixture does not hold the part): {text}")
        raise CalculixError(f"CalculiX failed (exit code {code}): {text}")


def read_results(folder: Path, job: str, n_nodes: int, expected: int) -> np.ndarray:
    """The displacements (expected, n_nodes, 3) of ``folder/<job>.frd``, checked: the file is there,
    holds ``expected`` result blocks and a finite value at every node."""
    path = Path(folder) / f"{job}.frd"
    if not path.is_file():
        raise CalculixError(f"CalculiX wrote no results ({path.name} is missing), though it ended without an "
                            f"error; see {job}.log")
    U = read_frd(path, n_nodes)
    if U.shape[0] != expected or not np.all(np.isfinite(U)):
        missing = int(np.sum(~np.isfinite(U).all(axis=(0, 2)))) if len(U) else n_nodes
        raise CalculixError(f"CalculiX returned {U.shape[0]} of {expected} result blocks in {path.name}"
                            + (f", {missing} of {n_nodes} nodes without results" if missing else ""))
    return U


def read_frd(path, n_nodes: int) -> np.ndarray:
    """Displacements of every step from a CalculiX ``.frd`` (fixed columns), shape (steps, n_nodes, 3)."""
    steps = []
    current = None
    with open(path, encoding="ascii", errors="replace") as fh:
        for line in fh:
            if line.startswith(" -4  DISP"):
                current = np.full((n_nodes, 3), np.nan)
            elif current is not None and line.startswith(" -1"):
                node = int(line[3:13]) - 1
                if 0 <= node < n_nodes:
                    current[node] = [float(line[13 + 12 * k: 25 + 12 * k]) for k in range(3)]
            elif current is not None and line.startswith(" -3"):
                steps.append(current)
                current = None
    return np.array(steps).reshape(len(steps), n_nodes, 3)
