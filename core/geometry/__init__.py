"""The part as the engine sees it: vertices (V, 3) in mm, faces, normals and regions.

Owns the mesh checks and normals (:mod:`.mesh`), the built-in demo part (:mod:`.parts`), the
coordinates of mesh files read from their own numbers (:mod:`.mesh_files`) and CAE decks as text
(:mod:`.decks`, their cards checked by :mod:`.deck_checks`; an Abaqus deck's includes inlined by
:mod:`.deck_text`, its shells, sets and sections read by :mod:`.abaqus_deck`; the numbers a deck
holds for CalculiX written by :mod:`.deck_numbers`). Imports numpy, scipy and :mod:`core.native` only: every other package builds on it.
"""
