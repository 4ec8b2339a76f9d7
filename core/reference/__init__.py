"""How a deviation is measured: references, measures and the compliant fixture.

Owns the references (nominal, best fit, N-2-1 locators, restrained: :mod:`.datums`), the measures
with their LSL / USL (:mod:`.measures`) and the fixture influence coefficients computed with
CalculiX (:mod:`.calculix`; its runs :mod:`.ccx_runs`, a failed run kept and explained
:mod:`.ccx_failures`). May import :mod:`core.geometry`, :mod:`core.zones`,
:mod:`core.sampling`, :mod:`core.analysis` and :mod:`core.runtime`.
"""
