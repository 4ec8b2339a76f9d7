"""How many threads the engine's linear algebra uses (numpy / scipy BLAS, through threadpoolctl when
it is installed; the extension bundles it)."""

from __future__ import annotations

import contextlib
import os
import sys


def available() -> bool:
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        return False
    return True


_controller_cache: list = []      # [(modules loaded when scanned, threadpoolctl.ThreadpoolController)]


def _controller():
    """threadpoolctl's controller of the thread pools loaded in this process. Finding them walks
    every loaded shared library (7 ms here, and a Monte Carlo asks five times), so the controller
    is kept until a module is imported (which may load another BLAS)."""
    from threadpoolctl import ThreadpoolController
    loaded = len(sys.modules)
    if not _controller_cache or _controller_cache[0][0] != loaded:
        _controller_cache[:] = [(loaded, ThreadpoolController())]
    return _controller_cache[0][1]


@contextlib.contextmanager
def limited(threads: int | None):
    """Run the block with at most ``threads`` BLAS threads (None or 0: as configured)."""
    if not threads or not available():
        yield
        return
    with _controller().limit(limits=int(threads)):
        yield


def blas_threads() -> int | None:
    """The BLAS thread count in effect now (None without threadpoolctl)."""
    if not available():
        return None
    counts = [i.get("num_threads") for i in _controller().info() if i.get("user_api") == "blas"]
    return max(counts) if counts else None


def solver_threads(threads: int | None) -> str:
    """OMP_NUM_THREADS for an external solver (CalculiX): ``threads``, else the environment's, else
    every core."""
    return str(int(threads)) if threads else os.environ.get("OMP_NUM_THREADS") or str(os.cpu_count() or 1)
