"""PSE Variation command line.

    .venv/bin/python pse_addon/cli.py run PRESET.toml [--mesh FILE] [--unit mm|m|in]
        [--out DIR] [--overwrite] [--samples Q] [--variants K] [--seed S]
        [--mode worst_case|statistical] [--allow-large]
        [--no-render] [--engine workbench|cycles] [--frames N]
    blender -b -P pse_addon/cli.py -- run PRESET.toml ...

Without --mesh it runs on the built-in demo part. Meshes come in through
Blender's importers (STL, OBJ, PLY, glTF) or as ``file.blend:ObjectName``.
Exit codes: 0 success, 2 bad usage or bad input, 1 internal error,
130 / 143 interrupted by SIGINT (Ctrl-C) / SIGTERM. Blender's own log is hidden
unless --verbose; --quiet keeps only warnings, errors and the result.

With the bpy module, everything temporary — Blender's session folder, the
isolated user-resources folder, the extension link — lives in one private
folder of the system's temporary directory, removed on every exit path.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import shutil
import sys
import tempfile
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPO = "pse_cli"
#: A run's private temporary folder: ``pse_cli_<owner token>_<random>``.
TEMP_PREFIX = "pse_cli_"


def _load_runtime(name: str):
    """core/runtime/<name>.py by path (it imports nothing of the package): it works before bpy loads."""
    spec = importlib.util.spec_from_file_location(f"_pse_{name}", ROOT / "core" / "runtime" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


interrupts = _load_runtime("interrupts")
owners = _load_runtime("owners")


def _argv():
    """Our arguments: after ``--`` inside a Blender binary, else sys.argv[1:]."""
    if "--" in sys.argv:
        return sys.argv[sys.argv.index("--") + 1:]
    return sys.argv[1:]


def _private_temp() -> Path | None:
    """A private temporary folder for this run (bpy module only), made the process's TMPDIR
    before Blender starts so that its session folder goes there too."""
    if "bpy" in sys.modules:
        return None                              # inside a Blender binary: it owns its temp folder
    _remove_stale_temps(Path(tempfile.gettempdir()))
    root = Path(tempfile.mkdtemp(prefix=f"{TEMP_PREFIX}{owners.token()}_"))
    for var in ("TMPDIR", "TEMP", "TMP"):
        os.environ[var] = str(root)
    tempfile.tempdir = str(root)
    user = root / "blender_user"
    user.mkdir()
    os.environ["BLENDER_USER_RESOURCES"] = str(user)
    return root


def _remove_stale_temps(folder: Path) -> None:
    """Remove the private folders of earlier runs that were killed before they could (their owner
    token names a process of this machine that no longer exists), and say so."""
    try:
        entries = list(folder.glob(f"{TEMP_PREFIX}*_*"))
    except OSError:
        return
    for p in entries:
        owner = p.name[len(TEMP_PREFIX):].rsplit("_", 1)[0]
        if not p.is_dir() or p.is_symlink() or not owners.is_gone(owner):
            continue
        shutil.rmtree(p, ignore_errors=True)
        if not p.exists():
            print(f"note: removed {p}: the temporary folder of an earlier run that was stopped before it "
                  f"could clean up (process {owners.parse(owner)[1]}, which no longer exists)", file=sys.stderr)


def _bootstrap(root: Path | None):
    """Import bpy and make sure the extension is enabled; returns the extension's package name."""
    cache = os.environ.get("XDG_CACHE_HOME")
    if root is not None:                          # Blender makes its thumbnail folders as it starts:
        os.environ["XDG_CACHE_HOME"] = str(root)  # in the private folder, not the user's ~/.cache
    try:
        import bpy
    finally:
        if root is not None and cache is None:
            del os.environ["XDG_CACHE_HOME"]
        elif root is not None:
            os.environ["XDG_CACHE_HOME"] = cache

    # isort: split
    import addon_utils  # Blender's own module: importable once bpy has put its scripts on the path

    for mod in list(sys.modules):
        if mod.startswith("bl_ext.") and mod.endswith(".pse_variation") and hasattr(bpy.types.Object, "pse"):
            return mod                       # an installed copy is already enabled
    base = root if root is not None else Path(tempfile.gettempdir())
    repo_dir = Path(tempfile.mkdtemp(prefix="pse_cli_ext_", dir=base))
    (repo_dir / "pse_variation").symlink_to(ROOT, target_is_directory=True)
    repos = bpy.context.preferences.extensions.repos
    if REPO not in [r.module for r in repos]:
        repos.new(name="PSE command line", module=REPO, custom_directory=str(repo_dir), source="USER")
    module = f"bl_ext.{REPO}.pse_variation"

    def fail(exc):
        raise exc

    addon_utils.enable(module, default_set=False, handle_error=fail)
    return module


def _quiet_blender(root: Path) -> None:
    """Send what Blender itself prints (its render log, "Saved:" lines, EGL noise) to ``blender.log``
    in the private temporary folder (a study keeps a copy); our own lines keep the terminal (through
    copies of the descriptors)."""
    sys.stdout.flush()
    sys.stderr.flush()
    out, err = os.dup(1), os.dup(2)
    log = os.open(root / "blender.log", os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
    os.dup2(log, 1)
    os.dup2(log, 2)
    os.close(log)
    sys.stdout = os.fdopen(out, "w", buffering=1, encoding="utf-8", errors="replace")
    sys.stderr = os.fdopen(err, "w", buffering=1, encoding="utf-8", errors="replace")


class _Tee:
    """--verbose: what is printed (Blender's and ours) goes to the terminal as it comes, standard
    output and error each to its own, and to ``blender.log`` in the private temporary folder,
    through a pipe per stream that a thread empties."""

    def __init__(self, root: Path):
        sys.stdout.flush()
        sys.stderr.flush()
        self.terminal = os.dup(1), os.dup(2)
        self.log = open(root / "blender.log", "ab")
        self.lock = threading.Lock()
        self.threads = []
        for fd, terminal in ((1, self.terminal[0]), (2, self.terminal[1])):
            read, write = os.pipe()
            thread = threading.Thread(target=self._pump, args=(read, terminal), daemon=True)
            thread.start()
            self.threads.append(thread)
            os.dup2(write, fd)
            os.close(write)

    def _pump(self, read, terminal) -> None:
        while chunk := os.read(read, 65536):
            os.write(terminal, chunk)
            with self.lock:
                self.log.write(chunk)
                self.log.flush()
        os.close(read)

    def end(self) -> None:
        """Put the terminal back; the pipes close and the threads write what is left."""
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(self.terminal[0], 1)
        os.dup2(self.terminal[1], 2)
        for thread in self.threads:
            thread.join(5.0)
        self.log.close()


def main(argv=None) -> int:
    argv = _argv() if argv is None else argv
    root = tee = None
    try:
        with interrupts.handled():
            root = _private_temp()
            if root is not None and "--verbose" not in argv:
                _quiet_blender(root)
            elif root is not None:
                tee = _Tee(root)
            try:
                with interrupts.deferred():         # a signal while Blender starts waits until it has
                    package = _bootstrap(root)
            except KeyboardInterrupt:
                raise
            except Exception as exc:  # pragma: no cover - a broken installation
                print(f"error: could not load the PSE Variation extension: {exc}", file=sys.stderr)
                return 1
            job = importlib.import_module(f"{package}.pse_addon.jobs.main")
            interrupts.adopt(importlib.import_module(f"{package}.core.runtime.interrupts"))
            if root is not None:                    # a study folder keeps a copy of it
                job.OUTPUT["blender_log"] = root / "blender.log"
            return job.main(argv)
    except KeyboardInterrupt:
        interrupts.ignore_further()
        print(f"\ninterrupted ({interrupts.name()}): nothing was written", file=sys.stderr, flush=True)
        return interrupts.exit_code()
    finally:
        if tee is not None:
            tee.end()
        if root is not None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    if "bpy" in sys.modules:
        # Everything is written and our temporary folder is gone: leave now, with our code. (A Blender
        # binary would otherwise exit 0; the bpy module of 4.2 crashes in its teardown once its session
        # folder has been removed.)
        os._exit(code)
    sys.exit(code)
