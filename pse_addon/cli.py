"""PSE Variation command line.

    .venv/bin/python pse_addon/cli.py run PRESET.toml [--mesh FILE] [--unit mm|m|in]
        [--out DIR] [--samples Q] [--variants K] [--seed S] [--mode worst_case|statistical]
        [--no-render] [--engine workbench|cycles] [--frames N]
    blender -b -P pse_addon/cli.py -- run PRESET.toml ...

Without --mesh it runs on the built-in demo part. Meshes come in through
Blender's importers (STL, OBJ, PLY, glTF) or as ``file.blend:ObjectName``.
Exit codes: 0 success, 2 bad usage or bad input, 1 internal error.
"""

from __future__ import annotations

import importlib
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPO = "pse_cli"


def _argv():
    """Our arguments: after ``--`` inside a Blender binary, else sys.argv[1:]."""
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    return sys.argv[1:]


def _bootstrap():
    """Import bpy (isolated user folder for the bpy module) and make sure the
    extension is enabled; returns the extension's package name."""
    if "bpy" not in sys.modules:
        os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="pse_cli_user_"))
    import bpy
    import addon_utils

    for mod in list(sys.modules):
        if mod.startswith("bl_ext.") and mod.endswith(".pse_variation") and hasattr(bpy.types.Object, "pse"):
            return mod                       # an installed copy is already enabled
    user = Path(os.environ.get("BLENDER_USER_RESOURCES") or tempfile.mkdtemp(prefix="pse_cli_user_"))
    repo_dir = Path(tempfile.mkdtemp(prefix="pse_cli_ext_", dir=user if user.is_dir() else None))
    (repo_dir / "pse_variation").symlink_to(ROOT, target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    if REPO not in [r.module for r in repos]:
        repos.new(name="PSE command line", module=REPO, custom_directory=str(repo_dir), source="USER")
    module = f"bl_ext.{REPO}.pse_variation"

    def fail(exc):
        raise exc

    addon_utils.enable(module, default_set=False, handle_error=fail)
    return module


def main(argv=None) -> int:
    argv = _argv() if argv is None else argv
    try:
        package = _bootstrap()
    except Exception as exc:  # pragma: no cover - a broken installation
        print(f"error: could not load the PSE Variation extension: {exc}", file=sys.stderr)
        return 1
    job = importlib.import_module(f"{package}.pse_addon.job")
    return job.main(argv)


if __name__ == "__main__":
    code = main()
    if "bpy" in sys.modules and sys.modules["bpy"].app.background and "--" in sys.argv:
        sys.stdout.flush()
        os._exit(code)                       # a Blender binary: leave with our exit code
    sys.exit(code)
