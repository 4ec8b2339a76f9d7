"""The parametric space envelope: the frame around the part and its volume basis.

Owns the one-dimensional bases and their tensor product (:mod:`.basis`: Bezier, B-spline, NURBS)
and :class:`.volume.Envelope` (control points, the weights W (V, g), deformation ``x + W dP``).
May import :mod:`core.runtime` and :mod:`core.native`.
"""
