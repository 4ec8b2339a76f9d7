"""Where the repository is, for tests that run its command lines or read its presets."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PRESETS = ROOT / "presets"
