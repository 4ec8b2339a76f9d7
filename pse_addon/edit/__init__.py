"""Edit Control Net: the envelope lattice as the part's live control.

Owns the edit session (:mod:`.session`) and the arithmetic of a live update into buffers
allocated once (:mod:`.live`). May import :mod:`pse_addon.scene` and :mod:`pse_addon.runner`.
"""
