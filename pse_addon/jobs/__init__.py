"""The command line and what it writes: the parser and the run (:mod:`.main`), the tools on a
study folder (:mod:`.tools`), what it prints (:mod:`.output`), importers of mesh files and decks,
renders, reports and exports.

Job code never reads panel properties; it calls the same steps (:mod:`pse_addon.runner`) as the
operators.
"""
