"""Checking the envelope against parts: fitting measured parts and scans, and the resolution sweep.

Owns :mod:`.fitting` (paper section VIII), :mod:`.scan_fit` (point to surface) and :mod:`.sweep`
(paper section IV). May import every package below :mod:`core.study`.
"""
