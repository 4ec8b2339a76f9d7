"""From a form tolerance to an influence radius per control point (paper eq. 4-7).

Owns the tolerance limits along the normals (:mod:`.tolerance`), the radii problem and its
report (:mod:`.radii`) and the convex solvers behind it (:mod:`.solvers`). Imports nothing of
the engine outside the package: the envelope's weights and the normals come in as arrays.
"""
