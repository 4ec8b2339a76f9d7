"""Run every benchmark in bench/ (each writes bench/results/<name>.json)."""

import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

for script in sorted(HERE.glob("bench_*.py")):
    if len(sys.argv) > 1 and not any(arg in script.stem for arg in sys.argv[1:]):
        continue
    print(f"== {script.name}", flush=True)
    runpy.run_path(str(script), run_name="__main__")
