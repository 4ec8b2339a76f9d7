"""numpy's standard normals, reproduced: what the compiled sampler needs to draw the same numbers.

``Generator(PCG64).standard_normal`` is a 256-layer ziggurat over the PCG64 stream (XSL-RR output
of a 128-bit LCG). :mod:`core.native`'s ``pse_reject_draw`` runs the same algorithm inlined with
the truncation test, so a block of the truncated Gaussian costs about one plain draw (numpy calls
the bit generator through a pointer for every number, then we read the block again to test and
scale it). For its numbers to be numpy's bit for bit, the kernel needs numpy's tables, which numpy
does not export. They are read here from numpy's generator itself, by setting the PCG64 state so
that its next outputs are chosen words and watching what ``standard_normal`` returns and how many
words it takes (:func:`tables`, about 30 ms once a process):

* ``wi[i]`` (the layer's width / 2^52) is the normal returned for the word with layer ``i`` and
  magnitude 1;
* ``ki[i]`` (the layer's fast-path bound) is the smallest magnitude that takes a second word;
* ``fi[i]`` (the density at the layer's edge) decides the wedge test ``(fi[i-1] - fi[i]) U + fi[i]
  < exp(-x^2 / 2)``; it is ``exp(-x_i^2 / 2)`` within an ulp, and the exact double is found by
  where that test turns, for a chosen ``x``, as the uniform ``U`` (the second word) crosses it;
* ``r`` (the tail's start) and ``1 / r`` come from the tail's draws.

Every value is confirmed by numpy's own answers, and the kernel is then run beside numpy on a
stream long enough to cross the tail and the wedges; where anything differs (another numpy, a
build that fuses the wedge's multiply-add) :func:`tables` returns None and the sampler keeps
numpy's draws, with the same samples.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import math
import sys

import numpy as np

__all__ = ["tables", "pcg64_words", "libm", "Tables"]

_M64 = (1 << 64) - 1
_M128 = (1 << 128) - 1
#: PCG64's multiplier (O'Neill's default 128-bit LCG multiplier) and its inverse mod 2^128.
_MULT = (2549297995355413924 << 64) + 4865540595714422341
_INV = pow(_MULT, -1, 1 << 128)
_MAG = 1 << 52                                  # the ziggurat's magnitudes are 52-bit


class Tables:
    """numpy's ziggurat, as the kernel takes it.

    Attributes
    ----------
    ki : ndarray, shape (256,), uint64
        Fast-path bounds of the magnitudes.
    real : ndarray, shape (514,), float64
        ``wi`` (256), ``fi`` (256), ``r``, ``1 / r``.
    exp, log1p : int
        Addresses of the C library's ``exp`` and ``log1p`` (numpy's wedge and tail call them).
    """

    def __init__(self, ki, wi, fi, r, inv_r, exp, log1p):
        self.ki = np.ascontiguousarray(ki, dtype=np.uint64)
        self.real = np.ascontiguousarray(np.concatenate([wi, fi, [r, inv_r]]), dtype=np.float64)
        self.exp, self.log1p = int(exp), int(log1p)

    def args(self) -> tuple:
        """The kernel's table arguments: (ki, wi fi r 1/r, exp, log1p)."""
        return self.ki.ctypes.data, self.real.ctypes.data, self.exp, self.log1p


def pcg64_words(bit_generator: np.random.PCG64) -> np.ndarray:
    """A PCG64's state as the kernel takes it: (state low, state high, increment low, increment
    high), shape (4,), uint64."""
    st = bit_generator.state["state"]
    s, inc = int(st["state"]), int(st["inc"])
    return np.array([s & _M64, s >> 64, inc & _M64, inc >> 64], dtype=np.uint64)


def _output(s: int) -> int:
    """PCG64's output for the (already stepped) state ``s``: XSL-RR."""
    x = ((s >> 64) ^ s) & _M64
    rot = s >> 122
    return ((x >> rot) | (x << ((64 - rot) & 63))) & _M64


def libm():
    """Addresses of ``exp`` and ``log1p`` of the C library numpy and Python call, or None."""
    names = {"win32": ["ucrtbase", "msvcrt"], "darwin": ["libSystem.B.dylib", None]}.get(
        sys.platform, [ctypes.util.find_library("m") or "libm.so.6", None])
    for name in names:
        try:
            lib = ctypes.CDLL(name)
            return ctypes.cast(lib.exp, ctypes.c_void_p).value, ctypes.cast(lib.log1p, ctypes.c_void_p).value
        except (OSError, AttributeError):
            continue
    return None


class _Probe:
    """numpy's generator with the next two words of its stream chosen."""

    def __init__(self):
        self.bg = np.random.PCG64(0)
        self.gen = np.random.Generator(self.bg)

    def prime(self, w1: int, w2: int) -> int:
        """Make the next two outputs ``w1`` and ``w2`` (states with a zero high word, so the output is
        the low word); returns the increment. The words must differ in parity (the increment is odd)."""
        inc = (w2 - w1 * _MULT) & _M128
        self.bg.state = {"bit_generator": "PCG64", "state": {"state": ((w1 - inc) * _INV) & _M128, "inc": inc},
                         "has_uint32": 0, "uinteger": 0}
        return inc

    def normal(self, word: int, second: int = 0) -> tuple[float, int]:
        """The normal numpy returns for the first word ``word`` and second ``second`` (adjusted in its
        lowest bit to the other parity), and how many words it took (up to 4)."""
        second = (second & ~1) | (1 - (word & 1))
        inc = self.prime(word, second)
        x = float(self.gen.standard_normal())
        s, n, t = int(self.bg.state["state"]["state"]), 1, word
        while t != s and n < 4:
            t, n = (t * _MULT + inc) & _M128, n + 1
        return x, n if t == s else 5


def _word(i: int, rabs: int, negative: bool = False) -> int:
    return (rabs << 9) | (int(negative) << 8) | i


def _uniform_word(k: int) -> int:
    """The word whose double is k 2^-53."""
    return k << 11


def _first_false(test, lo: int, hi: int) -> int:
    """Smallest k in [lo, hi] with test(k) false, given test is true then false (hi if none)."""
    while lo < hi:
        mid = (lo + hi) // 2
        if test(mid):
            lo = mid + 1
        else:
            hi = mid
    return lo


def _probe_tables():
    p = _Probe()
    wi = np.array([p.normal(_word(i, 1))[0] for i in range(256)])
    if not np.all(wi > 0):
        return None
    # ki: predicted from the widths (ki[i] = floor(2^52 x_{i-1} / x_i)), confirmed at the bound, else searched.
    ki = np.zeros(256, dtype=np.uint64)
    for i in range(256):
        guess = int(wi[i - 1] / wi[i] * _MAG) if i > 1 else 0
        if i == 0 or not (p.normal(_word(i, guess))[1] > 1 and (guess == 0 or p.normal(_word(i, guess - 1))[1] == 1)):
            guess = _first_false(lambda m: p.normal(_word(i, m))[1] == 1, 0, _MAG)
        ki[i] = guess
    # fi: exp(-x_i^2 / 2) within an ulp; the double that makes numpy's wedge turn where it turns.
    fi = np.empty(256)
    fi[0] = 1.0
    for i in range(1, 256):
        rabs = (int(ki[i]) + _MAG) // 2                       # a magnitude on the wedge's path
        x = rabs * float(wi[i])
        e = math.exp(-0.5 * x * x)

        def accepts(c, k, prev=float(fi[i - 1])):
            return (prev - c) * (k * 2.0 ** -53) + c < e

        def numpy_accepts(k):
            y, n = p.normal(_word(i, rabs), _uniform_word(k))
            return n == 2 and y == x

        base = math.exp(-0.5 * (float(wi[i]) * _MAG) ** 2)
        for step in (0, -1, 1, -2, 2, -3, 3):
            c = base
            for _ in range(abs(step)):
                c = math.nextafter(c, math.inf if step > 0 else -math.inf)
            turn = _first_false(lambda k: accepts(c, k), 0, 1 << 53)
            if 0 < turn < (1 << 53) and numpy_accepts(turn - 1) and not numpy_accepts(turn):
                fi[i] = c
                break
        else:
            return None
    # The tail: u = 0 gives x = r exactly (the next word is accepted unless it is 0).
    rabs = _MAG - 1 - 256                                     # bit 8 clear: the positive tail
    r, n = p.normal(_word(0, rabs), _uniform_word(0))
    if n != 3:
        return None
    # 1/r: the candidate near it whose tail draws numpy confirms.
    candidates = {1.0 / r}
    for _ in range(4):
        candidates |= {math.nextafter(c, d) for c in candidates for d in (0.0, 1.0)}
    for k in range(1, 400):
        u = 0.6 + 0.0009 * k
        kk = int(u * 2.0 ** 53)
        y, n = p.normal(_word(0, rabs), _uniform_word(kk))
        if n != 3:
            continue
        uu = kk * 2.0 ** -53
        candidates = {c for c in candidates if r + (-c) * math.log1p(-uu) == y}
        if len(candidates) <= 1:
            break
    if len(candidates) != 1:
        return None
    return ki, wi, fi, r, candidates.pop()


def _confirm(t: Tables) -> bool:
    """The kernel's normals equal numpy's over a stream that takes the tail and the wedges many times."""
    from .. import native
    lib = native.reject_kernel()
    if lib is None:
        return False
    for seed in (1, 2):
        bg = np.random.PCG64(seed)
        words = pcg64_words(bg)
        n = 1 << 17
        want = np.random.Generator(bg).standard_normal(n)
        got = np.empty(n)
        lib.pse_normal_fill(n, got.ctypes.data, words.ctypes.data, *t.args())
        if not (np.array_equal(want.view(np.uint64), got.view(np.uint64))
                and np.array_equal(words, pcg64_words(bg))):
            return False
    return True


def tables() -> Tables | None:
    """numpy's ziggurat read from numpy's generator and confirmed against it, or None (the compiled
    draw is then not used): where no compiled kernel loads (or ``PSE_NATIVE=0``), or where the probe
    or the confirmation fails."""
    from .. import native
    if native.reject_kernel() is None:
        return None
    return _confirmed_tables()


@functools.lru_cache(maxsize=None)
def _confirmed_tables() -> Tables | None:
    fns = libm()
    try:
        probed = _probe_tables()
        t = None if fns is None or probed is None else Tables(*probed, *fns)
        return t if t is not None and _confirm(t) else None
    except Exception:           # another numpy's state layout, say: its own draw is then used
        return None
