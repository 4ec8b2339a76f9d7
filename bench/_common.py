"""Shared helpers for the benchmarks: repeatable timing and JSON results."""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

RESULTS = ROOT / "bench" / "results"


def best_time(fn, repeat=7, number=1) -> float:
    """Best wall time of ``fn()`` over ``repeat`` rounds of ``number`` calls, seconds per call."""
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def best_times(fns: dict, rounds=15, number=1) -> dict:
    """Best wall time of each ``fn()`` of ``fns`` ({name: fn}), seconds per call, timed in turn
    round after round (interleaved, so that a slow spell of this noisy machine falls on all of them
    rather than on one)."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            t0 = time.perf_counter()
            for _ in range(number):
                fn()
            best[name] = min(best[name], (time.perf_counter() - t0) / number)
    return best


def write(name: str, data: dict) -> Path:
    """Write ``bench/results/<name>.json`` and print it."""
    import numpy as np
    import scipy

    RESULTS.mkdir(parents=True, exist_ok=True)
    data = dict(data)
    data["machine"] = {"python": platform.python_version(), "numpy": np.__version__,
                       "scipy": scipy.__version__, "processor": platform.machine()}
    path = RESULTS / f"{name}.json"
    path.write_text(json.dumps(data, indent=2))
    print(json.dumps(data, indent=2))
    return path
