"""A study from its preset to its results folder.

Owns the preset schema and validation (:mod:`.config`), the pipeline (:mod:`.pipeline`), the
result and its summary (:mod:`.result`), the results bundle (:mod:`.bundle`), the output folders
the tool may write (:mod:`.folders`) and the export of variants (:mod:`.export`). The top of the
engine: it may import every other package; none imports it.
"""
