"""Control-point moves inside the zones (paper section V).

Owns the sampler and its truncation (:mod:`.sampler`), numpy's normal draw reproduced for the
compiled sampler (:mod:`.ziggurat`), the sampler learned from measured parts (:mod:`.learned`) and
the named operation patterns (:mod:`.operations`). May import :mod:`core.geometry`,
:mod:`core.runtime` and :mod:`core.native`.
"""
