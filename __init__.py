"""PSE Variation — Blender extension entry point (the repository root is the extension root).

Only forwards ``register`` / ``unregister``; the import is deferred so that the
folder can also be imported outside Blender (e.g. by the test runner).
"""


def register():
    from .pse_addon import register as _register
    _register()


def unregister():
    from .pse_addon import unregister as _unregister
    _unregister()
