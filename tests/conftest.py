"""Make the repository root importable so that ``import core`` works in tests, and the shared
helpers of tests/support (parts, mesh files, the repository's paths) importable by name."""

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for path in (ROOT, ROOT / "tests" / "support"):
    if str(path) not in sys.path:
        sys.path.insert(0, str(path))
