"""The parametric space envelope: a Bezier / B-spline / NURBS volume around a part.

The envelope is a frame (origin, three orthonormal axes, three lengths, in mm)
and a tensor-product basis with ``counts = (l+1, m+1, n+1)`` control points.
A point ``x`` has local coordinates (paper eq. 9)::

    u = ((x - origin) . axes[0]) / size[0]   (likewise v, w)

and moves with the control-point displacements ``dP`` (paper eq. 2, 3, 11)::

    x' = x + sum_J W_J(u, v, w) dP_J

This *displacement form* never needs the undeformed control net to reproduce
``x``, so it is exact for every basis, and a uniform ``dP`` is a translation.
Control points are indexed ``J = (i*(m+1) + j)*(n+1) + k`` (C order of an array
shaped ``counts + (3,)``).
"""

from __future__ import annotations

import numpy as np

from . import basis as _basis

__all__ = ["Envelope", "FLAT_PADDING"]

#: Half-thickness, as a fraction of the largest side, given to an axis along
#: which the part has no extent (a flat sheet), so that nothing divides by zero.
FLAT_PADDING = 0.05

#: Local coordinates this far outside [0, 1] still count as inside (round-off).
_INSIDE_EPS = 1e-9


class Envelope:
    """A tensor-product control volume with a rectangular frame.

    Parameters
    ----------
    origin : array_like, shape (3,)
        Corner of the frame (u = v = w = 0), mm.
    axes : array_like, shape (3, 3)
        Rows are the orthonormal directions of u, v, w.
    size : array_like, shape (3,)
        Edge lengths of the frame along u, v, w, mm, all > 0.
    counts : tuple of 3 int
        Control points per axis, each >= 2.
    basis : {"bezier", "bspline", "nurbs"}
        ``bezier``: Bernstein polynomials of degree count - 1 per axis;
        ``bspline``: clamped B-splines of ``degree``; ``nurbs``: the same with
        a weight per control point.
    degree : int or tuple of 3 int, optional
        B-spline / NURBS degree per axis (default: ``min(3, count - 1)``).
        For ``bezier`` it must be omitted or equal ``count - 1``.
    knots : sequence of 3 array_like or None, optional
        Per-axis interior knots or full clamped knot vectors (B-spline / NURBS).
    weights : array_like, shape (g,) or counts, optional
        Positive NURBS control weights (default: all 1).
    """

    def __init__(self, origin, axes, size, counts=(2, 3, 4), basis="bezier",
                 degree=None, knots=None, weights=None):
        self.origin = _finite_vector(origin, "origin", 3)
        axes = np.asarray(axes, dtype=float)
        if axes.shape != (3, 3) or not np.all(np.isfinite(axes)):
            raise ValueError(f"axes must be a finite (3, 3) array, got shape {axes.shape}")
        if not np.allclose(axes @ axes.T, np.eye(3), atol=1e-9):
            raise ValueError("axes must be orthonormal (rows u, v, w)")
        self.axes = axes
        self.size = _finite_vector(size, "size", 3)
        if np.any(self.size <= 0):
            raise ValueError(f"frame size must be > 0 along every axis, got {self.size.tolist()} mm")
        self.counts = _check_counts(counts)
        if basis not in _basis.BASES:
            raise ValueError(f"unknown basis {basis!r}; valid: {', '.join(_basis.BASES)}")
        self.basis = basis
        self.bases = make_bases(self.counts, basis, degree, knots)
        self.degrees = tuple(b.degree for b in self.bases)
        self.control_weights = check_weights(weights, self.counts, basis)

    # ------------------------------------------------------------------ build
    @classmethod
    def around(cls, points, counts=(2, 3, 4), basis="bezier", degree=None, knots=None,
               weights=None, frame="aabb", padding=None):
        """The envelope enclosing ``points``.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Part points, mm.
        counts, basis, degree, knots, weights
            As for :class:`Envelope`.
        frame : {"aabb", "oriented"}
            ``aabb``: the axis-aligned bounding box (paper eq. 9);
            ``oriented``: a box along the principal axes of the points.
        padding : float, optional
            Each face is moved outward by ``padding`` times the largest side.
            ``None`` or ``0.0`` gives exactly the bounding box, except that an
            axis with no extent (a flat sheet) always gets a half-thickness of
            ``max(padding, FLAT_PADDING)`` times the largest side.

        Returns
        -------
        Envelope
        """
        pts = _check_points(points)
        if frame == "aabb":
            axes = np.eye(3)
        elif frame == "oriented":
            axes = _principal_axes(pts)
        else:
            raise ValueError(f"unknown frame {frame!r}; valid: aabb, oriented")
        pad = 0.0 if padding is None else float(padding)
        if not np.isfinite(pad) or pad < 0:
            raise ValueError(f"padding must be a finite number >= 0, got {padding!r}")
        proj = pts @ axes.T
        lo, hi = proj.min(axis=0), proj.max(axis=0)
        extent = hi - lo
        largest = extent.max()
        if not largest > 0:
            raise ValueError("the points have zero size: all points coincide")
        flat = extent <= 1e-9 * largest
        grow = np.where(flat, max(pad, FLAT_PADDING), pad) * largest
        lo, hi = lo - grow, hi + grow
        return cls(lo @ axes, axes, hi - lo, counts, basis, degree, knots, weights)

    # ------------------------------------------------------------ properties
    @property
    def g(self) -> int:
        """Number of control points."""
        return int(np.prod(self.counts))

    def index(self, i: int, j: int, k: int) -> int:
        """Flat index J of control point (i, j, k)."""
        return int(np.ravel_multi_index((i, j, k), self.counts))

    def ijk(self, J) -> np.ndarray:
        """(i, j, k) of flat indices J, shape (..., 3)."""
        return np.stack(np.unravel_index(np.asarray(J), self.counts), axis=-1)

    def parameters(self) -> np.ndarray:
        """Local coordinates of the rest control points, shape (g, 3).

        Greville abscissae of each axis (``i / l`` for Bezier), which give the
        control net linear precision.
        """
        gu, gv, gw = (b.greville() for b in self.bases)
        grid = np.stack(np.meshgrid(gu, gv, gw, indexing="ij"), axis=-1)
        return grid.reshape(-1, 3)

    # ------------------------------------------------------------ mapping
    def local_coords(self, points, outside="raise") -> np.ndarray:
        """Local coordinates (u, v, w) of points (paper eq. 9).

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points in the frame's coordinate system, mm.
        outside : {"raise", "clamp"}
            What to do with points outside the envelope: ``raise`` a
            ``ValueError`` (default), or ``clamp`` their coordinates onto
            ``[0, 1]`` (they then move like the nearest point of the boundary).

        Returns
        -------
        ndarray, shape (N, 3)
        """
        pts = _check_points(points, allow_empty=True)
        uvw = ((pts - self.origin) @ self.axes.T) / self.size
        if outside not in ("raise", "clamp"):
            raise ValueError(f"outside must be 'raise' or 'clamp', got {outside!r}")
        bad = np.any((uvw < -_INSIDE_EPS) | (uvw > 1 + _INSIDE_EPS), axis=1)
        if outside == "raise" and np.any(bad):
            excess = np.max(np.maximum(-uvw, uvw - 1)[bad]) * self.size.max()
            raise ValueError(
                f"{int(bad.sum())} of {len(pts)} points lie outside the envelope "
                f"(up to about {excess:.3g} mm); enlarge the padding or pass outside='clamp'"
            )
        return np.clip(uvw, 0.0, 1.0)

    def weights(self, points, outside="raise", sparse=None):
        """Weight matrix W of points: ``W[s, J] = W_J(u_s, v_s, w_s)``.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Points, mm.
        outside : {"raise", "clamp"}
            See :meth:`local_coords`.
        sparse : bool, optional
            Return a ``scipy.sparse.csr_array``. Default: sparse for a local
            basis (B-spline / NURBS with interior knots) whose rows are mostly zero
            (``core.envelope.basis.SPARSE_DENSITY``), dense otherwise.

        Returns
        -------
        ndarray or csr_array, shape (N, g)
            Non-negative, rows sum to 1.
        """
        uvw = self.local_coords(points, outside=outside)
        return _basis.tensor_weights(self.bases, uvw, self.control_weights, sparse=sparse)

    def control_points(self, displacements=None) -> np.ndarray:
        """Control point positions, shape (g, 3), mm.

        Parameters
        ----------
        displacements : array_like, shape (g, 3) or counts + (3,), optional
            Added to the rest positions.
        """
        rest = self.origin + (self.parameters() * self.size) @ self.axes
        if displacements is None:
            return rest
        return rest + self._check_displacements(displacements)

    def deform(self, points, displacements, outside="raise", weights=None) -> np.ndarray:
        """Deformed points ``x + W dP`` (paper eq. 2, 3), shape (N, 3), mm.

        Parameters
        ----------
        points : array_like, shape (N, 3)
            Nominal points, mm.
        displacements : array_like, shape (g, 3) or counts + (3,)
            Control point displacements dP, mm.
        outside : {"raise", "clamp"}
            See :meth:`local_coords`.
        weights : ndarray or sparse, shape (N, g), optional
            ``self.weights(points)`` if already computed (then a variant costs
            one product).
        """
        pts = _check_points(points, allow_empty=True)
        dP = self._check_displacements(displacements)
        W = self.weights(pts, outside=outside) if weights is None else weights
        if W.shape != (len(pts), self.g):
            raise ValueError(f"weights must have shape ({len(pts)}, {self.g}), got {W.shape}")
        return pts + W @ dP

    def sensitivity(self, points, J, outside="raise") -> np.ndarray:
        """Jacobian of deformed points with respect to control point J (eq. 8).

        ``d x'_s / d P_J = W_sJ I_3``.

        Returns
        -------
        ndarray, shape (N, 3, 3)
        """
        col = self.influence(points, J, outside=outside)
        return col[:, None, None] * np.eye(3)

    def influence(self, points, J, outside="raise") -> np.ndarray:
        """Influence map of control point J over the points: ``W[:, J]``, shape (N,)."""
        J = int(J)
        if not 0 <= J < self.g:
            raise ValueError(f"control point index {J} out of range 0..{self.g - 1}")
        W = self.weights(points, outside=outside)
        col = W[:, [J]]
        col = col.toarray() if hasattr(col, "toarray") else col
        return np.asarray(col).ravel()

    # ------------------------------------------------------------ persistence
    def to_dict(self) -> dict:
        """Arrays describing the envelope (keys of the results bundle)."""
        d = {
            "frame_origin": self.origin,
            "frame_axes": self.axes,
            "frame_size": self.size,
            "counts": np.asarray(self.counts, dtype=np.int64),
            "basis": np.asarray(self.basis),
            "degrees": np.asarray(self.degrees, dtype=np.int64),
        }
        if self.basis != "bezier":
            for name, b in zip("uvw", self.bases):
                d[f"knots_{name}"] = b.knots
        if self.basis == "nurbs":
            d["weights"] = self.control_weights
        return d

    @classmethod
    def from_dict(cls, d) -> "Envelope":
        """Inverse of :meth:`to_dict` (accepts an ``np.load`` result)."""
        basis = str(np.asarray(d["basis"]))
        knots = None
        degree = None
        if basis != "bezier":
            knots = [np.asarray(d[f"knots_{n}"]) for n in "uvw"]
            degree = tuple(int(x) for x in np.asarray(d["degrees"]))
        weights = np.asarray(d["weights"]) if basis == "nurbs" else None
        return cls(d["frame_origin"], d["frame_axes"], d["frame_size"],
                   tuple(int(c) for c in np.asarray(d["counts"])), basis, degree, knots, weights)

    def __repr__(self) -> str:
        return (f"Envelope(counts={self.counts}, basis={self.basis!r}, degrees={self.degrees}, "
                f"size={np.round(self.size, 3).tolist()} mm)")

    # ------------------------------------------------------------ helpers
    def _check_displacements(self, displacements) -> np.ndarray:
        dP = np.asarray(displacements, dtype=float)
        if dP.shape == tuple(self.counts) + (3,):
            dP = dP.reshape(self.g, 3)
        if dP.shape != (self.g, 3):
            raise ValueError(
                f"displacements must have shape ({self.g}, 3) or {tuple(self.counts) + (3,)}, "
                f"got {dP.shape}"
            )
        if not np.all(np.isfinite(dP)):
            raise ValueError("displacements contain NaN or infinite values")
        return dP


def _check_points(points, allow_empty=False) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {pts.shape}")
    if len(pts) == 0 and not allow_empty:
        raise ValueError("no points: the part is empty")
    if not np.all(np.isfinite(pts)):
        raise ValueError(f"points contain NaN or infinite values ({int((~np.isfinite(pts)).any(1).sum())} points)")
    return pts


def _finite_vector(x, name, n) -> np.ndarray:
    v = np.asarray(x, dtype=float).ravel()
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name} must be {n} finite numbers, got {x!r}")
    return v


def _check_counts(counts) -> tuple:
    try:
        counts = tuple(counts)
    except TypeError:
        raise ValueError(f"counts must be three integers, got {counts!r}") from None
    if len(counts) != 3:
        raise ValueError(f"counts must be three integers (u, v, w), got {counts!r}")
    return tuple(_basis.check_count(c) for c in counts)


def _per_axis(value, name):
    if value is None or np.ndim(value) == 0:
        return (value,) * 3
    value = tuple(value)
    if len(value) != 3:
        raise ValueError(f"{name} must be one value or three (u, v, w), got {value!r}")
    return value


def make_bases(counts, basis, degree, knots):
    degrees = _per_axis(degree, "degree")
    if basis == "bezier":
        if knots is not None:
            raise ValueError("knots apply to 'bspline' and 'nurbs' bases, not 'bezier'")
        for c, d in zip(counts, degrees):
            if d is not None and d != c - 1:
                raise ValueError(
                    f"a Bezier basis has degree count - 1 = {c - 1} on an axis with {c} "
                    f"control points, got degree {d}; use basis='bspline' for another degree"
                )
        return tuple(_basis.bernstein(c) for c in counts)
    if knots is None:
        knots = (None, None, None)
    else:
        knots = tuple(knots)
        if len(knots) != 3:
            raise ValueError("knots must be a sequence of three knot arrays (u, v, w)")
    return tuple(
        _basis.bspline(c, min(3, c - 1) if d is None else d, kn)
        for c, d, kn in zip(counts, degrees, knots)
    )


def check_weights(weights, counts, basis):
    g = int(np.prod(counts))
    if basis != "nurbs":
        if weights is not None:
            raise ValueError("control weights apply to the 'nurbs' basis only")
        return None
    if weights is None:
        return np.ones(g)
    w = np.asarray(weights, dtype=float)
    if w.shape == tuple(counts):
        w = w.ravel()
    if w.shape != (g,):
        raise ValueError(f"NURBS weights must have shape ({g},) or {tuple(counts)}, got {w.shape}")
    if not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise ValueError("NURBS weights must be finite and > 0")
    return w


def _principal_axes(pts) -> np.ndarray:
    """Right-handed principal axes of points, largest variance first, rows."""
    centred = pts - pts.mean(axis=0)
    _, vecs = np.linalg.eigh(centred.T @ centred)
    axes = vecs[:, ::-1].T.copy()
    for a in axes:  # deterministic sign: largest component positive
        if a[np.argmax(np.abs(a))] < 0:
            a *= -1
    if np.linalg.det(axes) < 0:
        axes[2] *= -1
    return axes
