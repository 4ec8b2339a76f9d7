"""The Monte Carlo's tiles on a Dask distributed cluster (optional: ``pip install distributed``).

The client draws the samples in order and keeps every sample-side sum itself (mean, covariance,
kept variants, measures), exactly as a local run does. Groups of chunks go to the workers as
float32 samples; each worker multiplies them with the study's deviation blocks (sent once to every
worker) and returns each sample's rho with its per-vertex max, min and exceedance counts. Those
merge exactly in any order (:class:`core.analysis.tiles.Totals`), so the results are identical to the
single-process run's, whatever the number of workers or the order tasks finish in.

The workers' code is :mod:`core.analysis.tile_reductions`, sent by value: they need numpy and scipy, not this
package (its import name differs between the command line, Blender and a plain ``import core``).
The compiled libraries go with the plan (:mod:`core.native.loader`, by value, and their bytes): a
worker without this package opens the one its CPU runs, so its results are the client's bits.
"""

from __future__ import annotations

import itertools

import numpy as np

from .. import native
from ..native import loader
from . import tile_reductions
from .tiles import TilePlan, Totals

__all__ = ["SchedulerError", "reduce_on_cluster", "client_for", "check_address"]

#: Samples per task (several chunks: a task's result is one set of per-vertex totals).
TASK_SAMPLES = 4096


class SchedulerError(ValueError):
    """The scheduler cannot be used (not installed, unreachable, workers without ``core``)."""


def check_address(address) -> str:
    """The scheduler address as given, checked for form (``tcp://host:port``, ``tls://``, ``inproc://``)."""
    text = str(address).strip()
    if "://" not in text or not text.split("://", 1)[1]:
        raise SchedulerError(f"scheduler address {address!r} is not of the form tcp://HOST:PORT")
    return text


_clients: dict = {}


def client_for(address):
    """A Dask client connected to ``address`` (one per address, reused by the study's runs)."""
    address = check_address(address)
    client = _clients.get(address)
    if client is not None and client.status == "running":
        return client
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError("a Dask scheduler needs dask.distributed: pip install distributed") from None
    try:
        client = Client(address, timeout=10, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise SchedulerError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    if not client.scheduler_info().get("workers"):
        client.close()
        raise SchedulerError(f"the Dask scheduler at {address} has no workers")
    _clients[address] = client
    return client


def reduce_on_cluster(address, plan: TilePlan, chunks, samples: int, rho: np.ndarray, totals: Totals,
                      progress=None, task_samples: int = TASK_SAMPLES) -> dict:
    """Send the chunks' tiles to the cluster; fill ``rho`` (Q,) and fold into ``totals``.

    Parameters
    ----------
    address : str
        The scheduler, ``tcp://host:port``.
    plan : TilePlan
    chunks : iterator of (start, X32)
        Samples in order, float32 (q, 3g); drawn lazily, so at most a few tasks' samples are in memory.
    samples : int
        Q.
    rho : ndarray, shape (Q,)
        Filled in place.
    totals : Totals
        Merged into.
    progress : callable(fraction), optional

    Returns
    -------
    dict
        ``{"scheduler": address, "workers": n, "tasks": count, "fold": [...]}``, the tile folds the
        workers ran (each ``native (...)`` or ``numpy (...)``, see :mod:`core.native`).
    """
    import cloudpickle
    from distributed import as_completed

    client = client_for(address)
    n_workers = len(client.scheduler_info()["workers"])
    cloudpickle.register_pickle_by_value(tile_reductions)
    cloudpickle.register_pickle_by_value(loader)
    # dask tries the standard pickle first, which would name our module for the worker to import; a
    # lambda cannot be pickled so, and cloudpickle then sends it and the kernel by value.
    task = lambda plan_data, X32, chunk, kernel=tile_reductions.reduce_group: kernel(plan_data, X32, chunk)  # noqa: E731
    # The blocks go to every worker once per plan (a study's analyses share one plan); the future
    # lives with the plan, and the workers drop the data when the plan is gone.
    # With them go the compiled libraries: a worker that cannot import this package opens them
    # instead of computing with numpy, so its tiles are the client's bits (tile_kernel.worker_library).
    # (The installer in a lambda, as the task below: pickle would name its module.)
    libraries = (lambda packed, install=loader.install: install(packed), native.packed())  # noqa: E731
    sent = plan.__dict__.setdefault("_scattered", {})
    plan_future = sent.get(address)
    if plan_future is None or plan_future.status != "finished":
        shipped = {**plan.data, "native": libraries}
        plan_future = sent[address] = client.scatter([shipped], broadcast=True, hash=False)[0]  # list: one future
    folds = sorted(set(client.run(lambda libs, kernel=tile_reductions.worker_fold: kernel({"native": libs}),
                                  libraries).values()))
    pending = {}
    done_samples = tasks = 0
    chunk = None

    def collect(fut):
        nonlocal done_samples
        start = pending.pop(fut)
        part_rho, *part = fut.result()
        rho[start:start + len(part_rho)] = part_rho
        totals.merge(*part)
        done_samples += len(part_rho)
        fut.release()
        if progress is not None:
            progress(done_samples / samples)

    try:
        finished = as_completed(loop=client.loop)
        for start, X32, q_chunk in _groups(chunks, task_samples):
            chunk = chunk or q_chunk
            while len(pending) >= 2 * n_workers:        # keep every worker busy, memory bounded
                collect(next(finished))
            fut = client.submit(task, plan_future, X32, chunk, pure=False)
            pending[fut] = start
            finished.add(fut)
            tasks += 1
        while pending:
            collect(next(finished))
    except BaseException:
        client.cancel(list(pending))
        raise
    return {"scheduler": address, "workers": n_workers, "tasks": tasks, "fold": folds}


def _groups(chunks, task_samples):
    """Consecutive chunks joined into task-sized groups: (start, X32, chunk size)."""
    it = iter(chunks)
    while True:
        first = next(it, None)
        if first is None:
            return
        start, X = first
        parts = [X]
        size = len(X)
        for _, Xn in itertools.islice(it, max(0, task_samples // max(len(X), 1) - 1)):
            parts.append(Xn)
            size += len(Xn)
        yield start, parts[0] if len(parts) == 1 else np.concatenate(parts), len(X)
