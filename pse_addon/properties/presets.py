"""Study presets (TOML) <-> the part's settings; the shipped and the user's presets."""

from __future__ import annotations

import tomllib
from pathlib import Path

import bpy

from ... import core
from . import config_store

SHIPPED = Path(__file__).resolve().parents[2] / "presets"


#: Blender's preset subfolder (``scripts/presets/pse_variation`` of the user's resources).
PRESET_SUBDIR = "pse_variation"


def user_dir(create: bool = False) -> Path:
    """Folder of the user's saved presets: Blender's own preset location for this tool."""
    return Path(bpy.utils.user_resource("SCRIPTS", path=f"presets/{PRESET_SUBDIR}", create=create))


def search_paths() -> list[str]:
    """Where the preset menu looks: the shipped presets, then every preset folder Blender knows."""
    return [str(SHIPPED)] + [p for p in bpy.utils.preset_paths(PRESET_SUBDIR) if Path(p) != SHIPPED]


def list_presets() -> list[tuple[str, Path, bool]]:
    """(name, path, is_user) for the shipped presets, then the user's: those of one part (an
    assembly's preset, with ``[[parts]]``, is not a part's configuration)."""
    out = [(p.stem, p, False) for p in sorted(SHIPPED.glob("*.toml")) if not _is_assembly(p)]
    udir = user_dir()
    if udir.is_dir():
        out += [(p.stem, p, True) for p in sorted(udir.glob("*.toml")) if not _is_assembly(p)]
    return out


def _is_assembly(path: Path) -> bool:
    try:
        return core.assembly.is_assembly(tomllib.loads(core.study.checks.read_preset_text(path)))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def apply_preset(part, path) -> "core.StudyConfig":
    """Load a preset into the part's configuration, whole (the engine validates it first)."""
    cfg = core.StudyConfig.from_toml(path)
    config_store.store(part, cfg)
    return cfg


def preset_text(part, name: str) -> str:
    """The part's configuration as a preset file named ``name``: every key kept as stored."""
    cfg = config_store.config_of(part)
    cfg.name = name
    return cfg.to_toml("Saved from Blender (PSE Variation).")
