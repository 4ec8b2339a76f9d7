"""Signals stop a command-line job even where Blender swallows the KeyboardInterrupt."""


def test_a_signal_whose_stop_was_swallowed_is_raised_again_at_the_next_check():
    """Blender reports and goes on where a KeyboardInterrupt is raised inside one of its handlers:
    ``interrupts.check()`` raises it again, in this instance or one that adopted its record."""
    import subprocess
    import sys
    from pathlib import Path
    code = """
import os, signal, importlib.util
from core.runtime import interrupts
spec = importlib.util.spec_from_file_location("_launcher_copy", "core/runtime/interrupts.py")
launcher = importlib.util.module_from_spec(spec); spec.loader.exec_module(launcher)
launcher.adopt(interrupts)
with launcher.handled():
    interrupts.check()                        # nothing received: nothing raised
    try:
        os.kill(os.getpid(), signal.SIGTERM)
        signal.sigtimedwait([], 0) if hasattr(signal, "sigtimedwait") else None
    except KeyboardInterrupt:
        pass                                  # swallowed, as a Blender handler would
    try:
        interrupts.check()
        print("not raised")
    except KeyboardInterrupt:
        print("raised", launcher.exit_code())
    launcher.ignore_further()
    interrupts.check()                        # stopping: no second raise
    print("done")
"""
    root = Path(__file__).resolve().parents[3]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["raised", "143", "done"]
