"""Sensitivity and resolution (paper section IV): how the envelope's resolution
and basis change the zones, the amount of variation, and how well the envelope
can represent a given deformation.

For each envelope in the sweep (Bezier with 2..6 control points per axis, and
quadratic B-splines): radius statistics, the RMS variation amplitude of its
sampled variants (normal deviation over vertices and samples), and the residual
RMS of its best (unconstrained) fit to a reference deformation — a smooth
field independent of every envelope, so that finer envelopes can show their
better representation.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from .envelope import Envelope
from .fitting import fit_measured
from .sampling import Sampler
from .tolerance import deviations
from .zones import solve_radii

__all__ = ["default_envelopes", "reference_deformation", "resolution_sweep"]


def default_envelopes(max_count=6):
    """(label, counts, basis, degree) for Bezier n x n x n (n = 2..max) and quadratic B-splines (n = 3..max)."""
    out = [(f"bezier {n}x{n}x{n}", (n, n, n), "bezier", None) for n in range(2, max_count + 1)]
    out += [(f"bspline p2 {n}x{n}x{n}", (n, n, n), "bspline", 2) for n in range(3, max_count + 1)]
    return out


def reference_deformation(points, amplitude=0.5) -> np.ndarray:
    """A smooth displacement field (V, 3), mm: a two-lobed waviness plus a twist over the part's box."""
    P = np.asarray(points, dtype=float)
    lo, size = P.min(axis=0), np.maximum(np.ptp(P, axis=0), 1e-9)
    u, v = ((P - lo) / size)[:, 0], ((P - lo) / size)[:, 1]
    thin = int(np.argmin(size))
    field = np.zeros_like(P)
    field[:, thin] = amplitude * (np.sin(2 * np.pi * u) * np.sin(np.pi * v) + (2 * u - 1) * (2 * v - 1) * 0.5)
    return field


def resolution_sweep(points, normals, tolerance, envelopes=None, mode="worst_case", eta=3.0,
                     max_radius=10.0, padding=0.02, samples=300, seed=0, reference=None, progress=None):
    """Run the sweep. Returns a list of dict rows (see the module docstring).

    Parameters
    ----------
    points, normals : ndarray (V, 3)
    tolerance : Tolerance, Limits or number
    envelopes : list of (label, counts, basis, degree), optional
    reference : ndarray (V, 3), optional
        Reference displacement field, mm (default :func:`reference_deformation`).
    """
    X = np.asarray(points, dtype=float)
    N = np.asarray(normals, dtype=float)
    ref = reference_deformation(X) if reference is None else np.asarray(reference, dtype=float)
    rows = []
    envelopes = envelopes or default_envelopes()
    for i, (label, counts, basis, degree) in enumerate(envelopes):
        t0 = time.perf_counter()
        env = Envelope.around(X, counts=counts, basis=basis, degree=degree, padding=padding)
        W = env.weights(X)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            zones = solve_radii(env, X, N, tolerance, mode=mode, eta=eta, max_radius=max_radius, weights=W)
        D = Sampler(zones.radii, eta=eta, truncate=(mode == "worst_case"), seed=seed).draw(samples)
        d = deviations(W, N, D)
        fit = fit_measured(env, X, N, X + ref, np.full(env.g, 1e9), W)
        r = zones.radii[~zones.frozen]
        rows.append({"label": label, "counts": list(counts), "basis": basis, "degree": list(env.degrees),
                     "g": env.g, "radius_min_mm": float(r.min()), "radius_mean_mm": float(r.mean()),
                     "radius_max_mm": float(r.max()),
                     "rms_variation_mm": float(np.sqrt(np.mean(d**2))),
                     "reference_fit_rms_mm": fit.free_rms_mm,
                     "reference_rms_mm": float(np.sqrt(np.mean(np.sum(ref**2, axis=1)))),
                     "capped": int(zones.capped.sum()), "uninfluenced": int(zones.uninfluenced.sum()),
                     "notes": [str(w.message) for w in caught],
                     "seconds": time.perf_counter() - t0})
        if progress is not None:
            progress((i + 1) / len(envelopes))
    return rows
