"""Sensitivity and resolution (paper section IV): how the envelope's resolution
and basis change the zones, the amount of variation, and how well the envelope
can represent a given deformation.

For each envelope in the sweep (Bezier with 2..6 control points per axis, and
quadratic B-splines): radius statistics, the RMS variation amplitude of its
sampled variants (normal deviation over vertices and samples), and the residual
RMS of its best (unconstrained) fit to a reference deformation (the zones and
the variation measured as the study measures its deviations: restrained, located
or best fit) — a smooth
field independent of every envelope, so that finer envelopes can show their
better representation.
"""

from __future__ import annotations

import time
import warnings

import numpy as np

from ..envelope.volume import Envelope
from ..reference.datums import nominal, on_envelope
from ..runtime.budget import variant_chunks
from ..sampling.sampler import Sampler
from ..zones.radii import solve_radii
from .fitting import fit_measured

__all__ = ["default_envelopes", "study_envelopes", "around_study", "reference_deformation", "resolution_sweep"]


def default_envelopes(max_count=6):
    """Bezier n x n x n (n = 2..max) and quadratic B-splines (n = 3..max), as envelope specs
    (dicts: ``label``, ``counts``, ``basis``, ``degree``, ``role`` = ``"sweep"``)."""
    out = [{"label": f"bezier {n}x{n}x{n}", "counts": (n, n, n), "basis": "bezier", "degree": None}
           for n in range(2, max_count + 1)]
    out += [{"label": f"bspline p2 {n}x{n}x{n}", "counts": (n, n, n), "basis": "bspline", "degree": 2}
            for n in range(3, max_count + 1)]
    return [dict(e, role="sweep") for e in out]


def study_envelopes(envelope_config) -> list:
    """The study's own envelope (``role = "study"``: counts, basis, degrees, knots, weights) and its
    neighbours with one control point more and one less along each axis (``role = "neighbour"``).

    A neighbour keeps the basis and degree (capped at count - 1) with uniform knots and unit NURBS
    weights, since the study's knots and weights belong to its own counts. A neighbour with fewer than
    two points along an axis does not exist and is left out."""
    e = envelope_config
    counts = tuple(int(c) for c in e.counts)
    degree = tuple(e.degree) if isinstance(e.degree, list) else e.degree

    def label(c, extra=""):
        return f"{e.basis} {'x'.join(map(str, c))}{extra}"
    out = [{"label": label(counts, " (study)"), "counts": counts, "basis": e.basis, "degree": degree,
            "knots": e.knots, "weights": e.weights, "role": "study"}]
    for axis in range(3):
        for step in (-1, 1):
            c = list(counts)
            c[axis] += step
            if c[axis] < 2:
                continue
            deg = None
            if e.basis != "bezier" and degree is not None:
                per = degree if isinstance(degree, tuple) else (degree,) * 3
                deg = tuple(min(int(d), n - 1) for d, n in zip(per, c))
            out.append({"label": label(c, f" ({'uvw'[axis]}{step:+d})"), "counts": tuple(c), "basis": e.basis,
                        "degree": deg, "knots": None, "weights": None, "role": "neighbour"})
    return out


def around_study(envelope_config, max_count=6) -> list:
    """The study's envelope and its neighbours, then the default sweep (without repeats)."""
    out = study_envelopes(envelope_config)
    seen = {(tuple(x["counts"]), x["basis"], x["degree"]) for x in out}
    for x in default_envelopes(max_count):
        key = (tuple(x["counts"]), x["basis"], x["degree"] if x["basis"] == "bezier" else (x["degree"],) * 3)
        if key not in seen and (tuple(x["counts"]), x["basis"], x["degree"]) not in seen:
            out.append(x)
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
                     max_radius=10.0, padding=0.02, samples=300, seed=0, reference=None, progress=None,
                     frame="aabb", datum=None):
    """Run the sweep. Returns a list of dict rows (see the module docstring).

    Parameters
    ----------
    points, normals : ndarray (V, 3)
    tolerance : Tolerance, Limits or number
    envelopes : list of dict (or (label, counts, basis, degree) tuples), optional
        Envelope specs (see :func:`default_envelopes`, :func:`study_envelopes`).
    reference : ndarray (V, 3), optional
        Reference displacement field, mm (default :func:`reference_deformation`).
    datum : Reference, optional
        How the study measures deviations (default nominal): every envelope's zones
        and variation are measured the same way (a restrained study's fixture, its
        locators, its best fit), rebuilt for that envelope
        (:func:`core.reference.datums.on_envelope`).
    """
    X = np.asarray(points, dtype=float)
    N = np.asarray(normals, dtype=float)
    ref = reference_deformation(X) if reference is None else np.asarray(reference, dtype=float)
    datum = nominal() if datum is None else datum
    required = getattr(tolerance, "required", np.ones(len(X), dtype=bool))
    rows = []
    envelopes = envelopes or default_envelopes()
    for i, spec in enumerate(envelopes):
        if not isinstance(spec, dict):
            spec = dict(zip(("label", "counts", "basis", "degree"), spec), role="sweep")
        label, counts, basis, degree = spec["label"], tuple(spec["counts"]), spec["basis"], spec.get("degree")
        t0 = time.perf_counter()
        env = Envelope.around(X, counts=counts, basis=basis, degree=degree, knots=spec.get("knots"),
                              weights=spec.get("weights"), frame=frame, padding=padding)
        W = env.weights(X)
        measured_as = on_envelope(datum, env, W, N, X, required)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            zones = solve_radii(env, X, N, tolerance, mode=mode, eta=eta, max_radius=max_radius, weights=W,
                                reference=measured_as)
        D = Sampler(zones.radii, eta=eta, truncate=(mode == "worst_case"), seed=seed).draw(samples)
        squares = sum(float(np.sum(measured_as.deviations(W, N, X, D[sl]) ** 2))   # (V, k) at a time
                      for sl in variant_chunks(len(X), len(D)))
        fit = fit_measured(env, X, N, X + ref, np.full(env.g, 1e9), W, correspondence="vertices")
        r = zones.radii[~zones.frozen]
        rows.append({"label": label, "role": spec.get("role", "sweep"), "counts": list(counts), "basis": basis,
                     "degree": list(env.degrees),
                     "g": env.g, "reference": measured_as.mode, "radius_min_mm": float(r.min()), "radius_mean_mm": float(r.mean()),
                     "radius_max_mm": float(r.max()),
                     "rms_variation_mm": float(np.sqrt(squares / max(1, len(X) * len(D)))),
                     "reference_fit_rms_mm": fit.free_rms_mm,
                     "reference_rms_mm": float(np.sqrt(np.mean(np.sum(ref**2, axis=1)))),
                     "capped": int(zones.capped.sum()), "uninfluenced": int(zones.uninfluenced.sum()),
                     "notes": [str(w.message) for w in caught],
                     "seconds": time.perf_counter() - t0})
        if progress is not None:
            progress((i + 1) / len(envelopes))
    return rows
