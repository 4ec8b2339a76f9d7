"""Saving a copy of the open file without evaluating the scene first.

``bpy.ops.wm.save_as_mainfile`` goes through the Python operator wrapper, which updates every view
layer before and after the call. Updating evaluates the part, and the evaluated part carries a copy
of all its shape keys: K x V x 12 bytes (0.6 GB for 50 variants of a million vertices) that the
save itself never reads, since a .blend stores the original data. The command line saves once, as
its last step, so it calls the operator underneath the wrapper (``_bpy.ops.call``, the call the
wrapper makes itself). The written file is the same: window manager, screens, shape keys and all.
"""

from __future__ import annotations

from pathlib import Path

import bpy


def _operator_call():
    """The wrapper's own operator call, or None where a Blender version does not have it."""
    try:
        import _bpy
    except ImportError:  # pragma: no cover - Blender always has it
        return None
    call = getattr(getattr(_bpy, "ops", None), "call", None)
    return call if callable(call) else None


def save_copy_unevaluated(path: Path | str, compress: bool = True) -> None:
    """Save a copy of the open file to ``path`` without updating (evaluating) the scene.

    Parameters
    ----------
    path : Path or str
        The .blend to write; the open file keeps its own path.
    compress : bool
        Write a compressed .blend.

    Raises
    ------
    RuntimeError
        If Blender did not finish the save.
    """
    args = {"filepath": str(path), "copy": True, "check_existing": False, "compress": compress}
    call = _operator_call()
    result = call("wm.save_as_mainfile", args) if call else bpy.ops.wm.save_as_mainfile(**args)
    if "FINISHED" not in result:
        raise RuntimeError(f"Blender did not save {path}: {sorted(result)}")
