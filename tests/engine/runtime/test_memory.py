"""Returning freed memory to the system between a study's phases (core/runtime/memory.py)."""

import sys
import threading

import numpy as np
import pytest

from core.runtime import memory


def _rss_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("VmRSS")) / 1024


@pytest.mark.skipif(not sys.platform.startswith("linux") or memory._malloc_trim() is None,
                    reason="glibc's malloc_trim (Linux)")
def test_memory_freed_in_a_worker_thread_goes_back_to_the_system():
    """A worker thread's 1 MB blocks, freed after the mapping threshold has grown (as after the
    Monte Carlo's tiles), stay in its arena until released."""
    def work():
        big = np.ones(24 * 2**20 // 8)                # freeing a mapped block raises glibc's threshold
        del big
        blocks = [np.ones(2**20 // 8) for _ in range(300)]
        keep = blocks[-1]                             # the arena's top stays in use: no automatic trim
        del blocks
        held.append(keep)
    held = []
    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    before = _rss_mb()
    assert memory.release_free_memory() is True
    after = _rss_mb()
    assert before - after > 150, (before, after)
    assert held[0].sum() == 2**20 // 8                # what is in use is untouched


def test_release_is_harmless_where_there_is_nothing_to_release():
    x = np.arange(10.0)
    first = memory.release_free_memory()
    assert memory.release_free_memory() == first
    assert x.sum() == 45.0

