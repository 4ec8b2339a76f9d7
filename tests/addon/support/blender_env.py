"""Real Blender (the bpy module) with the extension installed the Blender way
from this repository, in an isolated user folder."""

from __future__ import annotations

import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
REPO = "pse_dev"
MODULE = f"bl_ext.{REPO}.pse_variation"

_user = tempfile.mkdtemp(prefix="pse_blender_user_")
os.environ["BLENDER_USER_RESOURCES"] = _user   # before bpy is imported

import bpy  # noqa: E402

# isort: split
import addon_utils  # noqa: E402  (Blender's own module: importable once bpy has put its scripts on the path)


def install_from_repo() -> None:
    """A local extension repository whose package folder is this repository."""
    repo_dir = Path(_user) / "extensions_dev"
    repo_dir.mkdir(parents=True, exist_ok=True)
    link = repo_dir / "pse_variation"
    if not link.exists():
        link.symlink_to(ROOT, target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    if REPO not in [r.module for r in repos]:
        repos.new(name="PSE dev", module=REPO, custom_directory=str(repo_dir), source="USER")
    addon_utils.enable(MODULE, default_set=True, handle_error=_raise)
    if not hasattr(bpy.types.Object, "pse"):
        raise RuntimeError("the extension did not register")


def _raise(exc):
    raise exc


def extension_module():
    return sys.modules[MODULE]


def fresh_scene():
    """An empty scene (the extension stays enabled)."""
    bpy.ops.wm.read_homefile(use_empty=True)
    if not hasattr(bpy.types.Object, "pse"):
        install_from_repo()
    return bpy.context.scene
