"""What the panel edits: the part's settings (``object.pse``), its stored configuration, presets and preferences.

The only code that converts panel properties to and from a :class:`core.StudyConfig`. May import
:mod:`pse_addon.scene` (to show a setting's effect) and the engine.
"""
