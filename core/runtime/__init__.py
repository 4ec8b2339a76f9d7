"""What a computation runs within: threads, memory, signals and the size limits.

Owns the BLAS thread limits (:mod:`.threads`), giving memory back between phases
(:mod:`.memory`), signals as an orderly stop (:mod:`.interrupts`) and which process owns a
temporary folder (:mod:`.owners`) -- both loaded by path by the command line before Blender
starts: they import nothing of the package -- and the estimate of a study's cost (:mod:`.budget`). Imports nothing of the engine.
"""
