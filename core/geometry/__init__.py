"""The part as the engine sees it: vertices (V, 3) in mm, faces, normals and regions.

Owns the mesh checks and normals (:mod:`.mesh`), the built-in demo part (:mod:`.parts`), the
coordinates of mesh files read from their own numbers (:mod:`.mesh_files`) and CAE decks as text
(:mod:`.decks`, their cards checked by :mod:`.deck_checks`). Imports numpy, scipy and :mod:`core.native` only: every other package builds on it.
"""
