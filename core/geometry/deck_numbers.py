"""Reals written into a deck so that the solver reads them as meant.

CalculiX reads at most 20 characters of a number and silently cuts a longer one, which may still
parse, to another value: ``1.234567890123456e-05`` (21 characters) is read as ``1.23456789012345``
then ``6e-0`` is lost, i.e. 1.23; an ``*EQUATION`` coefficient of 22 characters stops the run.
Python's ``repr`` of a float needs up to 24. :func:`calculix_number` writes the shortest text of
at most 20 characters that reads back to the same float64 where one exists (``repr``), else the
most significant digits that fit, never a cut exponent: every real reads back, cut at 20
characters, within 1e-12 relative (13 significant digits at the least, for a negative number
with a three-digit exponent; :func:`read_cut` is such a reader, for the tests and for
naming what CalculiX would read of a user's own long number).

Nastran decks keep their own field widths (8 characters small field, 16 large field, free field
as given): :func:`nastran_number`.
"""

from __future__ import annotations

__all__ = ["CALCULIX_WIDTH", "calculix_number", "nastran_number", "read_cut"]

#: The characters of a number CalculiX reads.
CALCULIX_WIDTH = 20


def calculix_number(v) -> str:
    """``v`` as at most 20 characters that CalculiX reads back to ``v`` (exactly where ``repr`` fits,
    else to 13 or more significant digits).

    >>> calculix_number(-3.834879035340796e-13)
    '-3.8348790353408e-13'
    """
    return _fit(float(v), CALCULIX_WIDTH)


def nastran_number(v, width: int | None = None) -> str:
    """``v`` for a Nastran field of ``width`` characters (8 or 16; None: free field, any length):
    the shortest text that reads back exactly, where that fits, else the most digits that do."""
    v = float(v)
    return repr(v) if width is None else _fit(v, width)


def _fit(v: float, width: int) -> str:
    if v != v or v in (float("inf"), float("-inf")):
        raise ValueError(f"a deck cannot hold the number {v!r}")
    text = repr(v)
    if len(text) <= width:
        return text
    best = None
    for digits in range(16, -1, -1):
        for text in (f"{v:.{digits}e}", f"{v:.{digits + 1}g}"):
            text = _short_exponent(text)
            if len(text) <= width and _error(text, v) < (float("inf") if best is None else _error(best, v)):
                best = text                  # (a rounding up past the largest float is no candidate)
        if best is not None:
            return best
    raise ValueError(f"the number {v!r} does not fit a {width}-character field")


def _short_exponent(text: str) -> str:
    """``1.5e-05`` -> ``1.5e-5``: the exponent without its leading zeros (one more digit fits)."""
    mantissa, e, exponent = text.partition("e")
    if not e:
        return text
    sign = exponent[0] if exponent[:1] in "+-" else ""
    digits = exponent.lstrip("+-").lstrip("0") or "0"
    return f"{mantissa}e{'-' if sign == '-' else ''}{digits}"


def _error(text: str, v: float) -> float:
    return abs(float(text) - v)


def read_cut(field: str, width: int = CALCULIX_WIDTH) -> float:
    """What a reader that takes at most ``width`` characters of a field makes of it (CalculiX: 20);
    the field's blanks around it are not counted. Raises ValueError where the cut does not parse."""
    return float(field.strip()[:width])
