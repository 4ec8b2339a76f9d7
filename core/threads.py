"""How many threads the engine's linear algebra uses (numpy / scipy BLAS, through threadpoolctl when
it is installed; the extension bundles it)."""

from __future__ import annotations

import contextlib
import os


def available() -> bool:
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        return False
    return True


@contextlib.contextmanager
def limited(threads: int | None):
    """Run the block with at most ``threads`` BLAS threads (None or 0: as configured)."""
    if not threads or not available():
        yield
        return
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=int(threads)):
        yield


def blas_threads() -> int | None:
    """The BLAS thread count in effect now (None without threadpoolctl)."""
    if not available():
        return None
    from threadpoolctl import threadpool_info
    counts = [i.get("num_threads") for i in threadpool_info() if i.get("user_api") == "blas"]
    return max(counts) if counts else None


def solver_threads(threads: int | None) -> str:
    """OMP_NUM_THREADS for an external solver (CalculiX): ``threads``, else the environment's, else
    every core."""
    return str(int(threads)) if threads else os.environ.get("OMP_NUM_THREADS") or str(os.cpu_count() or 1)
