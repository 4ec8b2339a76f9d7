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


def apply(stops, x) -> np.ndarray:
    """Colours (N, 4), float32 (what Blender stores), of values ``x`` in [0, 1] (clipped), linear
    between stops. Each channel goes straight into the output: a stack of four float64 channels was
    0.1 GB at a million vertices."""
    x = np.clip(np.nan_to_num(np.asarray(x, dtype=float), nan=0.0), 0.0, 1.0)
    pos = np.array([p for p, _ in stops])
    col = np.array([c for _, c in stops])
    out = np.empty(x.shape + (4,), dtype=np.float32)
    for i in range(4):
        out[..., i] = np.interp(x, pos, col[:, i])
    return out


def deviation_colors(ratio) -> np.ndarray:
    """Colours of signed deviation / limit (-1 .. 1)."""
    return apply(DIVERGING, 0.5 * np.asarray(ratio, dtype=float) + 0.5)
