"""Everything that writes Blender data: lattice, zones, variants, heat map, legend, ghost, nets,
markers, and the results kept in the file.

Never reads panel properties; each module takes objects and arrays as values. What the extension
made inside a datablock is recorded by :mod:`.made`; every name it gives is in :mod:`pse_addon.names`.
"""
