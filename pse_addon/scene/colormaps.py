"""Colour maps shared by the static heat maps (numpy) and the Geometry Nodes
ramp, so that both give the same colour for the same value."""

from __future__ import annotations

import numpy as np

#: Diverging map for signed deviation / limit, positions over [-1, 1] mapped to [0, 1]:
#: blue (at the lower limit) -> white (nominal) -> red (at the upper limit).
DIVERGING = [(0.0, (0.02, 0.10, 0.45, 1.0)), (0.3, (0.20, 0.45, 0.90, 1.0)),
             (0.5, (0.92, 0.92, 0.92, 1.0)), (0.7, (0.95, 0.40, 0.20, 1.0)),
             (1.0, (0.60, 0.00, 0.05, 1.0))]

#: Sequential map for magnitudes in [0, 1] (risk, std / limit, radius).
SEQUENTIAL = [(0.0, (0.18, 0.09, 0.33, 1.0)), (0.25, (0.13, 0.37, 0.56, 1.0)),
              (0.5, (0.12, 0.62, 0.54, 1.0)), (0.75, (0.55, 0.82, 0.27, 1.0)),
              (1.0, (0.99, 0.91, 0.14, 1.0))]


class Ramp:
    """A colour map evaluated again and again on values of one shape, into buffers it owns.

    A live edit colours every vertex at each update; with its work arrays allocated once, no update
    pays for fresh memory (on a KVM host a fresh 1 MB array costs as much as the arithmetic).

    Parameters
    ----------
    stops : list of (position, (r, g, b, a))
        Positions increasing over [0, 1].
    shape : int or tuple
        Shape of the values; colours are ``shape + (4,)``.
    """

    def __init__(self, stops, shape):
        self.pos = np.array([p for p, _ in stops], dtype=float)
        col = np.array([c for _, c in stops], dtype=float)
        self.col = np.ascontiguousarray(col.T)                                  # (4, S)
        self.slope = np.ascontiguousarray(((col[1:] - col[:-1]) / np.diff(self.pos)[:, None]).T)  # (4, S - 1)
        shape = (shape,) if np.isscalar(shape) else tuple(shape)
        self.out = np.empty(shape + (4,), dtype=np.float32)
        self._x = np.empty(shape)
        self._t = np.empty(shape)
        self._c = np.empty(shape)
        self._j = np.empty(shape, dtype=np.intp)
        self._above = np.empty(shape, dtype=bool)

    def __call__(self, x) -> np.ndarray:
        """Colours (shape + (4,)), float32, of ``x`` in [0, 1] (clipped; NaN as 0), linear between
        stops; the returned array is this ramp's and is overwritten by the next call."""
        xc, j, t, c = self._x, self._j, self._t, self._c
        np.fmax(x, 0.0, out=xc)                  # fmax takes 0 over NaN
        np.fmin(xc, 1.0, out=xc)
        j.fill(0)
        for p in self.pos[1:-1]:                 # the stop pair of each value: one compare per stop
            np.greater_equal(xc, p, out=self._above)
            j += self._above
        np.take(self.pos, j, out=t, mode="wrap")     # j is in range: "wrap" is not buffered as "raise" is
        np.subtract(xc, t, out=t)                # x - position of the pair's first stop
        base = xc                                # x is no longer needed: its buffer takes the stop colours
        for i in range(4):
            np.take(self.slope[i], j, out=c, mode="wrap")
            c *= t
            np.take(self.col[i], j, out=base, mode="wrap")
            c += base
            self.out[..., i] = c
        return self.out


def apply(stops, x) -> np.ndarray:
    """Colours (N, 4), float32 (what Blender stores), of values ``x`` in [0, 1] (clipped; NaN as
    0), linear between stops (a new array; see :class:`Ramp` to colour repeatedly)."""
    x = np.asarray(x, dtype=float)
    return Ramp(stops, x.shape)(x)


def deviation_colors(ratio) -> np.ndarray:
    """Colours of signed deviation / limit (-1 .. 1)."""
    return apply(DIVERGING, 0.5 * np.asarray(ratio, dtype=float) + 0.5)
