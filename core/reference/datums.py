"""Deviation references: how a deviation is measured (docs/design.md, section 3).

Every deviation the tool reports is linear in the control moves,
``d_s = sum_J a_sJ . dP_J``, with one 3-vector ``a_sJ`` per vertex s and control
point J (mm per mm):

``nominal`` (the paper)
    ``a_sJ = W_sJ n_s``: the move along the normal in the CAD frame.
``best_fit`` (form, ISO 1101 without datums)
    The least-squares small rigid motion of the variant over the required
    vertices is removed. With ``G_s = [n_s, x_s x n_s]`` (the normal deviation of
    a rigid motion ``u = t + w x x`` is ``G_s (t, w)``), the rigid motion is
    ``theta = G_R^+ A_R dP`` and ``a = A - G Theta``.
``restrained`` (ISO 10579, a compliant part clamped in its fixture)
    ``u_r = u - sum_c S_c (m_c . u(p_c))`` with ``S_c`` the finite-element
    displacement field of a unit move of fixture DOF c (:mod:`core.reference.calculix`):
    ``a_sJ = W_sJ n_s - sum_c (n_s . S_c(x_s)) W_J(p_c) m_c``.
``locators`` (an N-2-1 checking fixture)
    The rigid motion that brings each locator ``i`` (point ``p_i``, direction
    ``m_i``) back onto its nominal position along ``m_i``:
    ``H theta = L dP`` with ``H_i = [m_i, p_i x m_i]`` and ``L_i = m_i W(p_i)``
    (least squares when N > 6); a scheme with ``rank H < 6`` leaves a rigid
    motion free and is refused, naming it.

The rigid map ``Theta`` (6, g, 3) is computed once; applying it costs nothing per
sample (the Monte Carlo uses the projected matrix). Zones stay exact and convex
with ``B_sJ = |a_sJ|``: worst case ``sum_J r_J B_sJ <= t_s``, statistical
``sum_J r_J^2 B_sJ^2 <= t_s^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..geometry.mesh import find_group

__all__ = ["Reference", "MODES", "nominal", "best_fit", "locators", "restrained", "on_envelope", "rigid_rows",
           "resolve_points", "describe_motion"]

MODES = ("nominal", "best_fit", "locators", "restrained")
_AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def rigid_rows(points, directions) -> np.ndarray:
    """Rows ``[m, p x m]`` (k, 6): the move along ``m`` at ``p`` of a small rigid motion (t, w)."""
    P = np.asarray(points, dtype=float)
    M = np.asarray(directions, dtype=float)
    return np.hstack([M, np.cross(P, M)])


@dataclass
class Reference:
    """A linear deviation reference.

    Attributes
    ----------
    mode : str
        ``nominal``, ``best_fit`` or ``locators``.
    theta : ndarray, shape (6, g, 3) or None
        Rigid motion (t, w) removed per unit control move; None for ``nominal``.
    locators : list of dict
        Resolved locators: ``point`` (3,), ``direction`` (3,) unit, ``source``.
    notes : list of str
    """

    mode: str = "nominal"
    theta: np.ndarray | None = None
    locators: list = field(default_factory=list)
    notes: list = field(default_factory=list)
    #: Restrained state: S (N, V, 3) fixture influence fields and their normal parts (V, N).
    sensitivity: np.ndarray | None = None
    vertex_basis: np.ndarray | None = None
    fixture: list = field(default_factory=list)

    def _basis(self, points, directions, index):
        """Per-row coefficients of the correction: ``[m, x x m]`` (rigid) or ``m . S_c`` (restrained)."""
        if self.vertex_basis is None:
            return rigid_rows(points, directions)
        return self.vertex_basis[slice(0, len(points)) if index is None else index]

    @property
    def is_nominal(self) -> bool:
        return self.theta is None

    def rows(self, W, normals, points, index=None) -> np.ndarray:
        """``a_sJ`` of the given vertices, shape (h, g, 3).

        Parameters
        ----------
        W : ndarray or sparse (h, g)
        normals, points : ndarray (h, 3)
        index : slice or ndarray of int, optional
            Which vertices these rows are (default: the first h); the restrained
            state needs it for its per-vertex influence coefficients.
        """
        Wd = W.toarray() if sp.issparse(W) else np.asarray(W, dtype=float)
        N = np.asarray(normals, dtype=float)
        a = Wd[:, :, None] * N[:, None, :]
        if self.theta is not None:                 # one GEMM (h, n) x (n, g 3), not einsum's loops
            a -= (self._basis(points, N, index) @ self.theta.reshape(len(self.theta), -1)).reshape(a.shape)
        return a

    def point_rows(self, W, points, directions, vertices=None) -> np.ndarray:
        """Rows of point measures: ``m . u_ref(p)`` per unit control move, shape (k, g, 3).

        ``W`` (k, g) are the envelope weights of the points ``p``; ``directions``
        (k, 3) unit vectors ``m``; ``vertices`` (k,) their nearest vertices (the
        restrained state takes the influence fields there)."""
        Wd = W.toarray() if sp.issparse(W) else np.asarray(W, dtype=float)
        M = np.asarray(directions, dtype=float)
        a = Wd[:, :, None] * M[:, None, :]
        if self.theta is not None:
            if self.sensitivity is None:
                basis = rigid_rows(points, M)
            else:
                basis = np.einsum("kc,nkc->kn", M, self.sensitivity[:, np.asarray(vertices)])
            a -= np.einsum("sa,ajc->sjc", basis, self.theta)
        return a

    def restrained_displacements(self, W, displacements) -> np.ndarray:
        """Restrained displacement fields of variants, ``u - sum_c S_c (m_c . u(p_c))``, (K, V, 3), mm.

        ``W`` (V, g) dense or sparse (never densified), ``displacements`` (K, g, 3) mm."""
        D = np.asarray(displacements, dtype=float)
        U = np.empty((len(D), W.shape[0], 3))
        for k, d in enumerate(D):
            U[k] = W @ d
        if self.sensitivity is None:
            return U
        moves = np.einsum("njc,kjc->kn", self.theta, D)                 # m_c . u(p_c) per variant
        U -= np.einsum("kn,nvc->kvc", moves, self.sensitivity)
        return U

    def deviations(self, W, normals, points, displacements) -> np.ndarray:
        """Deviations ``d = sum_J a_sJ . dP_J`` of variants, shape (V, K), mm.

        ``displacements`` (K, g, 3); ``points`` all V vertices in order. Without forming the rows:
        ``d = N . (W dP) - basis (theta . dP)``, the free deviation less the removed motion's
        (rigid, or the fixture's response), each (V, K)."""
        from ..zones.tolerance import deviations

        D = np.asarray(displacements, dtype=float)
        free = deviations(W, normals, D)
        if self.theta is None:
            return free
        moves = self.theta.reshape(len(self.theta), -1) @ D.reshape(len(D), -1).T        # (n, K)
        free -= self._basis(points, np.asarray(normals, dtype=float), None) @ moves
        return free

    def correction_basis(self, points, normals) -> np.ndarray | None:
        """What :meth:`deviation_of` subtracts per unit removed motion, shape (V, n); None for nominal.

        ``points``, ``normals`` (V, 3): all V vertices in order. Computed once, it serves every
        variant of the same vertices."""
        if self.theta is None:
            return None
        return self._basis(points, np.asarray(normals, dtype=float), None)

    def deviation_of(self, shift, normals, displacements, basis=None, out=None) -> np.ndarray:
        """One variant's deviations from its free shift, shape (V,), mm.

        Parameters
        ----------
        shift : ndarray (V, 3)
            ``W dP``, the variant's displacement of every vertex, mm (already computed by the caller,
            which also shows it: forming it again was half of an interactive update).
        normals : ndarray (V, 3)
        displacements : ndarray (g, 3)
            ``dP``, mm.
        basis : ndarray (V, n), optional
            :meth:`correction_basis` of the same vertices; required unless the reference is nominal.
        out : ndarray (V,), optional
            Where to write the result.

        Equal to ``deviations(W, normals, points, displacements[None])[:, 0]``.
        """
        if self.theta is not None and basis is None:
            raise ValueError("a best-fit, locator or restrained reference needs its correction basis")
        d = np.einsum("vc,vc->v", np.asarray(shift, dtype=float), np.asarray(normals, dtype=float), out=out)
        if self.theta is None:
            return d
        moves = self.theta.reshape(len(self.theta), -1) @ np.asarray(displacements, dtype=float).ravel()
        d -= basis @ moves
        return d

    def magnitudes(self, W, normals, points, block: int = 8192) -> np.ndarray:
        """``B_sJ = |a_sJ|`` of every vertex, shape (V, g) (blocks of ``block`` vertices)."""
        V, g = W.shape
        out = np.empty((V, g))
        for lo in range(0, V, block):
            hi = min(V, lo + block)
            out[lo:hi] = np.linalg.norm(self.rows(W[lo:hi], normals[lo:hi], points[lo:hi], slice(lo, hi)), axis=2)
        return out

    def describe(self) -> str:
        if self.mode == "nominal":
            return "nominal (CAD frame)"
        if self.mode == "best_fit":
            return "best fit (least-squares rigid motion removed over the required vertices)"
        if self.mode == "restrained":
            kinds = [f["kind"] for f in self.fixture]
            return (f"restrained in its fixture ({kinds.count('locator')} locators, {kinds.count('clamp')} clamps; "
                    "CalculiX influence coefficients)")
        return f"locators ({len(self.locators)}: {'3-2-1' if len(self.locators) == 6 else 'N-2-1'} scheme)"

    def to_json(self) -> dict:
        return {"mode": self.mode, "description": self.describe(),
                "locators": [{"name": l.get("name"), "point": np.round(l["point"], 9).tolist(),
                              "direction": np.round(l["direction"], 12).tolist(), "source": l["source"],
                              "vertex": l.get("vertex"), "snap_mm": l.get("snap_mm")}
                             for l in self.locators], "notes": list(self.notes),
                "fixture": [{"name": f["name"], "kind": f["kind"], "point": np.round(f["point"], 9).tolist(),
                             "direction": f["direction"].tolist(), "vertex": int(f["vertex"]),
                             "snap_mm": float(f["snap_mm"])} for f in self.fixture]}


def nominal() -> Reference:
    return Reference("nominal")


def best_fit(W, normals, points, required, block: int = 8192) -> Reference:
    """The least-squares rigid motion over the required vertices, removed.

    Rigid motions the part cannot show along its normals (in-plane sliding of a
    flat sheet) are left alone (pseudo-inverse), with a note."""
    req = np.flatnonzero(required)
    g = W.shape[1]
    GtG = np.zeros((6, 6))
    GtA = np.zeros((6, g, 3))
    for lo in range(0, len(req), block):
        idx = req[lo:lo + block]
        Wb = W[idx]
        Wb = Wb.toarray() if sp.issparse(Wb) else np.asarray(Wb)
        N = np.asarray(normals)[idx]
        G = rigid_rows(np.asarray(points)[idx], N)
        GtG += G.T @ G
        GtA += np.einsum("sa,sj,sc->ajc", G, Wb, N)
    vals, vecs = np.linalg.eigh(GtG)
    keep = vals > 1e-10 * vals.max()
    inv = (vecs[:, keep] / vals[keep]) @ vecs[:, keep].T
    notes = []
    if not keep.all():
        notes.append("best fit: " + "; ".join(describe_motion(v) for v in vecs[:, ~keep].T)
                     + " cannot be seen along the normals and is not removed")
    return Reference("best_fit", np.einsum("ab,bjc->ajc", inv, GtA), [], notes)


def locators(envelope, locs) -> Reference:
    """The rigid motion that puts the locators back along their directions, removed.

    Parameters
    ----------
    envelope : Envelope
    locs : list of dict
        Resolved locators (see :func:`resolve_points`): ``point``, ``direction``.

    Raises
    ------
    ValueError
        Fewer than 6 locators, or a scheme that leaves a rigid motion free.
    """
    if len(locs) < 6:
        raise ValueError(f"reference.locators: a locating scheme needs at least 6 locators (3-2-1), got {len(locs)}")
    P = np.array([l["point"] for l in locs])
    M = np.array([l["direction"] for l in locs])
    H = rigid_rows(P, M)
    scale = max(1.0, float(np.abs(P).max()))
    # Columns of H carry mm (rotations): compare singular values of the scaled matrix.
    Hs = H / np.r_[np.ones(3), np.full(3, scale)]
    _, ss, vts = np.linalg.svd(Hs)
    if ss.min() < 1e-9 * ss.max():
        free = vts[-1] / np.r_[np.ones(3), np.full(3, scale)]
        raise ValueError(f"reference.locators: the locating scheme leaves a rigid motion free: "
                         f"{describe_motion(free)}; add or re-orient locators")
    Wp = envelope.weights(P, outside="clamp")
    Wp = Wp.toarray() if sp.issparse(Wp) else np.asarray(Wp)
    L = Wp[:, :, None] * M[:, None, :]                           # (N, g, 3)
    theta = np.einsum("ai,ijc->ajc", np.linalg.pinv(H), L)
    notes = [] if len(locs) == 6 else [f"{len(locs)} locators: the rigid motion is a least-squares fit over them"]
    return Reference("locators", theta, list(locs), notes)


def restrained(envelope, fixture, sensitivity, normals, notes=None) -> Reference:
    """The restrained state of a compliant part in its fixture (see the module docstring).

    Parameters
    ----------
    fixture : list of dict
        Resolved fixture DOFs (:func:`core.reference.calculix.resolve_fixture`): ``point``, ``direction``.
    sensitivity : ndarray (N, V, 3)
        Influence fields S_c of the fixture DOFs, mm per mm.
    normals : ndarray (V, 3)
    """
    P = np.array([f["point"] for f in fixture])
    M = np.array([f["direction"] for f in fixture])
    Wp = envelope.weights(P, outside="clamp")
    Wp = Wp.toarray() if sp.issparse(Wp) else np.asarray(Wp)
    theta = Wp[:, :, None] * M[:, None, :]                          # (N, g, 3): m_c . u(p_c) per unit move
    S = np.asarray(sensitivity, dtype=float)
    basis = np.einsum("vc,nvc->vn", np.asarray(normals, dtype=float), S)
    return Reference("restrained", theta, [], list(notes or []), S, basis, list(fixture))


def on_envelope(reference: Reference, envelope, W, normals, points, required) -> Reference:
    """The same reference for another envelope of the same part (a resolution sweep).

    The datums (locators, the fixture and its influence fields ``S``) belong to the
    part, not to the envelope: only ``theta``, which goes through the control
    points, is rebuilt, with no second CalculiX run. ``W`` (V, g) are the new
    envelope's weights of ``points`` (V, 3); ``required`` (V,) bool."""
    if reference.mode == "restrained":
        return restrained(envelope, reference.fixture, reference.sensitivity, normals, reference.notes)
    if reference.mode == "locators":
        return locators(envelope, reference.locators)
    if reference.mode == "best_fit":
        return best_fit(W, normals, points, required)
    return nominal()


def describe_motion(v) -> str:
    """A rigid motion (t, w) (6,) in words: a translation along, or a rotation about, an axis."""
    v = np.asarray(v, dtype=float)
    t, w = v[:3], v[3:]
    if np.linalg.norm(w) < 1e-9 * max(np.linalg.norm(t), 1e-300):
        d = t / np.linalg.norm(t)
        return f"translation along {_vec(d)}"
    axis = w / np.linalg.norm(w)
    point = np.cross(w, t) / np.dot(w, w)                         # point of the axis nearest the origin
    return f"rotation about the axis along {_vec(axis)} through {_vec(point, 1)} mm"


def _vec(v, digits=3) -> str:
    v = np.where(np.abs(v) < 10 ** -(digits + 1), 0.0, v)
    return "[" + ", ".join(f"{x:.{digits}g}" for x in v) + "]"


def unit_vector(d, what: str) -> np.ndarray:
    """``d`` (3,) scaled to unit length without overflow or underflow (by its largest component
    first: ``[0, 1e200, 1e200]`` is ``[0, 0.707, 0.707]``, not ``[0, 0, 0]``)."""
    d = np.asarray(d, dtype=float)
    big = float(np.max(np.abs(d))) if d.size else 0.0
    if not (big > 0 and np.isfinite(big)):
        raise ValueError(f"{what}: the direction has zero length" if big == 0 else f"{what}: the direction is not finite")
    if not 1e-150 < big < 1e150:             # its squares would overflow or underflow: scale it first
        d = d / big
    return d / np.linalg.norm(d)


def resolve_points(specs, vertices, normals, groups, what="locator") -> list:
    """Points and directions of locators or measures, mm.

    Each spec has ``point = [x, y, z]`` or ``group = "name"`` (the group's
    centroid and mean normal), and ``direction`` = ``"normal"`` (the normal of
    the nearest vertex, or the group's mean normal), ``"x" | "y" | "z"`` or a
    vector. Returns dicts with ``point``, ``direction`` (unit), ``vertex``
    (nearest vertex), ``snap_mm`` and ``source``.
    """
    X = np.asarray(vertices, dtype=float)
    N = np.asarray(normals, dtype=float)
    out = []
    for i, spec in enumerate(specs):
        label = spec.get("name", f"{what} {i}")
        if "group" in spec:
            name = spec["group"]
            mask = np.asarray(find_group(groups, name, f"{what} '{label}'"), dtype=bool)
            if not mask.any():
                raise ValueError(f"{what} '{label}': vertex group '{name}' is empty")
            p = X[mask].mean(axis=0)
            n = N[mask].sum(axis=0)
            source = f"group {name}"
        else:
            p = np.asarray(spec["point"], dtype=float)
            n = None
            source = "point"
        vertex = int(np.argmin(np.sum((X - p) ** 2, axis=1)))
        if n is None or np.linalg.norm(n) < 1e-12:
            n = N[vertex]
        d = spec.get("direction", "normal")
        if isinstance(d, str):
            d = n if d == "normal" else np.asarray(_AXES[d])
        d = unit_vector(d, f"{what} '{label}'")
        out.append({"name": spec.get("name"), "point": p, "direction": d, "vertex": vertex,
                    "snap_mm": float(np.linalg.norm(X[vertex] - p)), "source": source})
    return out
