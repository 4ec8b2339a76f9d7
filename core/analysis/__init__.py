"""How often variants conform and where the part is at risk.

Owns the streaming Monte Carlo (:mod:`.monte_carlo`), its vertex-side tiles (:mod:`.tiles`) and
their exact reductions (:mod:`.tile_reductions`, self-contained: sent by value to Dask workers),
the closed-form statistics of Gaussian sampling (:mod:`.exact`) and the cluster runner
(:mod:`.cluster`). May import :mod:`core.sampling`, :mod:`core.zones`, :mod:`core.runtime` and
:mod:`core.native`.
"""
