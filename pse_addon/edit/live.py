"""The arithmetic of a live Edit Control Net update, into buffers allocated once per session.

An update moves one lattice point at a time, so the part's displacement ``W dP`` changes by one
column of W times that point's move: :class:`LiveShape` keeps the displacement and adds the moved
columns (W stored by columns, so a column is one contiguous read), and forms the whole product only
when many points moved at once. The deviations come from that displacement
(:meth:`core.reference.datums.Reference.deviation_of`), not from a second product, and every per-vertex
array is a buffer of the session: on a virtual machine a fresh megabyte costs as much as the
arithmetic done in it. No bpy here: the caller writes the results into Blender.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..scene import colormaps

#: Above this share of moved points, the whole product replaces the column updates.
FULL_PRODUCT_SHARE = 0.25


def column_weights(envelope, points, block: int = 16384):
    """``W`` (V, g) of ``points`` (V, 3), mm, stored by columns: Fortran order when dense (built in
    blocks of rows, so W is never held twice), CSC when sparse (a local B-spline basis)."""
    points = np.asarray(points, dtype=float)
    first = envelope.weights(points[:block], outside="clamp")
    if sp.issparse(first):
        return sp.csc_array(envelope.weights(points, outside="clamp"))
    W = np.empty((len(points), first.shape[1]), order="F")
    W[:len(first)] = first
    for lo in range(block, len(points), block):
        W[lo:lo + block] = envelope.weights(points[lo:lo + block], outside="clamp")
    return W


class LiveShape:
    """A part deformed by its control net, updated from one net to the next.

    Parameters
    ----------
    weights : ndarray (V, g), Fortran order, or sparse (V, g)
        From :func:`column_weights` (other layouts are copied into it).
    normals, points : ndarray (V, 3)
        Unit normals and nominal vertices, mm.
    reference : core.reference.datums.Reference
        The deviation reference (nominal, best fit, locators).
    lower, upper : ndarray (V,)
        Limits, mm (lower < 0 < upper where required).
    required : ndarray (V,) bool
    basis_co : ndarray (V, 3) float32
        The Basis shape key, scene units.
    mm_per_unit : float
    """

    def __init__(self, weights, normals, points, reference, lower, upper, required, basis_co, mm_per_unit):
        if sp.issparse(weights):
            self.W = sp.csc_array(weights)
        else:
            self.W = np.asfortranarray(weights, dtype=float)
        V, self.g = self.W.shape
        normals = np.asarray(normals, dtype=float)
        self.reference = reference
        self.basis = reference.correction_basis(points, normals)
        # Per-vertex vectors are held by coordinate, (3, V): a column update and the product
        # dP^T W^T then run over long rows (numpy's loops over rows of 3 were 5-10x slower).
        self._normals = np.ascontiguousarray(normals.T)
        self._shift = np.zeros((3, V))                 # (W dP)^T, mm
        self._work = np.empty((3, V))
        required = np.asarray(required, dtype=bool)
        self.any_required = bool(required.any())
        # Ratio = d / upper above, d / |lower| below, 0 where not required (heatmap.deviation_ratio).
        self.inv_upper = np.divide(1.0, upper, out=np.zeros(V), where=required)
        self.inv_lower = np.divide(-1.0, lower, out=np.zeros(V), where=required)
        self.basis_co = np.asarray(basis_co, dtype=np.float32).reshape(V, 3)
        self.mm_per_unit = float(mm_per_unit)
        self.displacements = None                      # (g, 3) dP of the shift, mm
        self.deviation = np.empty(V)                   # mm
        self.ratio = np.empty(V)                       # deviation / limit
        self.coordinates = np.empty((V, 3), dtype=np.float32)     # the edited shape, scene units
        self._scale = np.empty(V)
        self._above = np.empty(V, dtype=bool)
        self._ramp = colormaps.Ramp(colormaps.DIVERGING, V)
        self.full_products = 0                         # how many updates formed W dP whole (for tests)

    @property
    def shift(self) -> np.ndarray:
        """``W dP`` (V, 3) of the last move, mm (a view)."""
        return self._shift.T

    def move(self, dP, whole: bool = False) -> float:
        """Deform by control moves ``dP`` (g, 3), mm; returns rho (max |deviation| / limit).

        ``whole`` forms ``W dP`` whole whatever moved (the column updates agree with it to rounding)."""
        dP = np.asarray(dP, dtype=float)
        last = self.displacements
        moved = np.flatnonzero(np.any(dP != last, axis=1)) if last is not None and not whole else None
        if not dP.any():
            self._shift.fill(0.0)                      # back at rest: exactly the nominal
        elif moved is None or len(moved) > FULL_PRODUCT_SHARE * self.g:
            self._product(dP)
        else:
            for j in moved:
                self._add_column(j, dP[j] - last[j])
        self.displacements = dP.copy()
        self._deform()
        return self._deviations()

    def colors(self) -> np.ndarray:
        """Colours (V, 4) float32 of the last move's deviation / limit (this object's buffer)."""
        half = self._scale                             # free until the next move
        np.multiply(self.ratio, 0.5, out=half)
        half += 0.5
        return self._ramp(half)

    def _product(self, dP) -> None:
        if sp.issparse(self.W):
            self._shift[...] = (self.W @ dP).T
        else:
            np.matmul(dP.T, self.W.T, out=self._shift)     # (3, g) x (g, V): W^T is C-contiguous
        self.full_products += 1

    def _add_column(self, j, delta) -> None:
        if sp.issparse(self.W):
            lo, hi = self.W.indptr[j], self.W.indptr[j + 1]
            rows = self.W.indices[lo:hi]
            self._shift[:, rows] += delta[:, None] * self.W.data[lo:hi]
            return
        column = self.W[:, j]                          # contiguous: W is stored by columns
        for c in range(3):
            np.multiply(column, delta[c], out=self._work[c])
        self._shift += self._work

    def _deform(self) -> None:
        np.divide(self._shift, self.mm_per_unit, out=self._work)
        for c in range(3):
            np.add(self.basis_co[:, c], self._work[c], out=self.coordinates[:, c])

    def _deviations(self) -> float:
        self.reference.deviation_of(self.shift, self._normals.T, self.displacements, self.basis, out=self.deviation)
        np.greater_equal(self.deviation, 0.0, out=self._above)
        np.copyto(self._scale, self.inv_lower)
        np.copyto(self._scale, self.inv_upper, where=self._above)
        np.multiply(self.deviation, self._scale, out=self.ratio)
        if not self.any_required:
            return 0.0
        np.abs(self.ratio, out=self._scale)            # 0 where not required: the max is over the required
        return float(self._scale.max())
