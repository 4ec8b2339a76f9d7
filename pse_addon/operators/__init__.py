"""The operators ``bpy.ops.pse.*``: each has a poll, undo, progress for long work, and turns a user
error into a clear report (never a traceback). They call :mod:`pse_addon.runner` and may import
:mod:`pse_addon.properties`, :mod:`pse_addon.scene`, :mod:`pse_addon.edit` and :mod:`pse_addon.jobs`.
"""
