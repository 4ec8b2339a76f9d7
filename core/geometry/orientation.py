"""Whether a mesh's faces are consistently oriented: the edges whose two faces disagree, and the
smallest number of faces to flip, per connected component (compiled kernels where they load,
numpy and scipy otherwise; the same counts).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from .. import native

__all__ = ["OrientationReport", "orientation_report"]


@dataclass
class OrientationReport:
    """Consistency of face winding over edges shared by two faces.

    Attributes
    ----------
    n_faces : int
    inconsistent_edges : int
        Manifold edges whose two faces traverse them in the same direction.
    flipped_faces : int
        Faces whose winding disagrees with the majority of their connected
        component (the fewest flips that make the mesh consistent, per
        component, when it is orientable).
    flipped_share : float
        ``flipped_faces / n_faces``.
    boundary_edges, non_manifold_edges : int
        Edges used by one face, and by more than two faces.
    orientable : bool
        False when some component cannot be oriented consistently (a Moebius strip).
    """

    n_faces: int
    inconsistent_edges: int
    flipped_faces: int
    flipped_share: float
    boundary_edges: int
    non_manifold_edges: int
    orientable: bool

    @property
    def consistent(self) -> bool:
        return self.inconsistent_edges == 0


def orientation_report(faces, n_vertices: int) -> OrientationReport:
    """Check that faces are consistently oriented; report the share that is not."""
    kernel = native.orient_kernel()
    if kernel is not None and isinstance(faces, np.ndarray) and faces.ndim == 2 and len(faces) \
            and faces.size < 2**30 and n_vertices < 2**30 and faces.min() >= 0:
        # one polygon size, no padding: the kernel reads the array as it is
        _check_indices(int(faces.max()), n_vertices)
        flat = faces.astype(np.int32).ravel()
        return _orientation_native(kernel, flat, np.arange(0, flat.size + 1, faces.shape[1], dtype=np.int32),
                                   n_vertices, size=faces.shape[1], checked=True)
    flat, sizes = _corners(faces)
    n_faces = len(sizes)
    if n_faces == 0:
        return OrientationReport(0, 0, 0, 0.0, 0, 0, True)
    if kernel is not None and max(len(flat), n_vertices) < 2**30:
        starts = np.zeros(n_faces + 1, dtype=np.int32)
        np.cumsum(sizes, out=starts[1:])
        return _orientation_native(kernel, flat.astype(np.int32), starts, n_vertices)
    return _orientation_numpy(flat, sizes, n_vertices)


def _corners(faces):
    """Every face's corners in one array (H,) int64 and the faces' sizes (F,) (-1 padding dropped)."""
    if isinstance(faces, np.ndarray) and faces.ndim == 2 and np.any(faces < 0):
        faces = [f[f >= 0] for f in faces.astype(np.int64)]    # -1 padding of mixed polygon sizes
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        face_list = faces.astype(np.int64)
        return face_list.ravel(), np.full(len(face_list), face_list.shape[1])
    face_list = list(faces)
    sizes = np.array([len(f) for f in face_list], dtype=np.int64)
    flat = np.concatenate([np.asarray(f, dtype=np.int64) for f in face_list]) if face_list else np.zeros(0, np.int64)
    return flat, sizes


def _orientation_numpy(flat, sizes, n_vertices: int) -> OrientationReport:
    """:func:`orientation_report` with numpy and scipy: half-edges paired by sorting, face parities
    propagated along one BFS forest by pointer doubling."""
    n_faces = len(sizes)
    starts = np.r_[0, np.cumsum(sizes)[:-1]]
    owner = np.repeat(np.arange(n_faces), sizes)
    if sizes.min() == sizes.max():               # one polygon size: the next corner by rolling columns
        nxt = np.roll(flat.reshape(n_faces, -1), -1, axis=1).ravel()
    else:
        pos = np.arange(len(flat)) - starts[owner]
        nxt = flat[starts[owner] + (pos + 1) % sizes[owner]]
    a, b = flat, nxt
    forward = a < b
    key = np.minimum(a, b) * np.int64(n_vertices) + np.maximum(a, b)
    order = np.argsort(key)
    key_s = key[order]
    # Runs of equal keys in the sorted half-edges: the uses of one edge.
    starts_e = np.flatnonzero(np.r_[True, key_s[1:] != key_s[:-1]])
    count = np.diff(np.r_[starts_e, len(key_s)])
    boundary = int(np.sum(count == 1))
    non_manifold = int(np.sum(count > 2))
    pair = starts_e[count == 2]
    e1, e2 = order[pair], order[pair + 1]
    f1, f2 = owner[e1], owner[e2]
    same_dir = forward[e1] == forward[e2]
    inconsistent = int(np.sum(same_dir & (f1 != f2)))
    # Parity of each face relative to a root of its component, propagated along a
    # BFS tree: parity(child) = parity(parent) xor (the pair disagrees).
    keep = f1 != f2
    f1, f2, same_dir = f1[keep], f2[keep], same_dir[keep]
    n_comp, labels = connected_components(
        sp.coo_array((np.ones(len(f1), dtype=np.int8), (f1, f2)), shape=(n_faces, n_faces)), directed=False)
    roots = np.empty(n_comp, dtype=np.int64)
    roots[labels[::-1]] = np.arange(n_faces - 1, -1, -1)            # the first face of each component
    # A virtual node joined to one face of every component gives one BFS for all.
    virtual = n_faces
    g1 = np.r_[f1, np.full(len(roots), virtual)]
    g2 = np.r_[f2, roots]
    graph = sp.coo_array((np.ones(len(g1), dtype=np.int8), (g1, g2)), shape=(n_faces + 1, n_faces + 1)).tocsr()
    _, pred = breadth_first_order(graph, virtual, directed=False, return_predecessors=True)
    parent = pred[:n_faces].astype(np.int64)
    step = _parent_flags(parent, f1, f2, same_dir, e1[keep], e2[keep], owner, sizes, n_faces, virtual)
    # Pointer doubling towards the virtual node (its own ancestor, parity 0): after round r,
    # parity holds the xor over 2^r steps.
    anc = np.r_[parent, virtual]
    parity = np.r_[step, False]
    while True:
        nxt_anc = anc[anc]
        parity ^= parity[anc]
        if np.array_equal(nxt_anc, anc):
            break
        anc = nxt_anc
    parity = parity[:n_faces]
    orientable = bool(np.all((parity[f1] ^ parity[f2]) == same_dir))
    n_odd = np.bincount(labels, weights=parity, minlength=n_comp)
    n_all = np.bincount(labels, minlength=n_comp)
    flipped = int(np.minimum(n_odd, n_all - n_odd).sum())
    return OrientationReport(n_faces, inconsistent, flipped, flipped / n_faces,
                             boundary, non_manifold, orientable)


def _check_indices(largest: int, n_vertices: int, smallest: int = 0) -> None:
    if smallest < 0 or largest >= n_vertices:
        raise ValueError(f"face indices must lie in 0..{n_vertices - 1}, found {smallest}..{largest}")


def _orientation_native(lib, flat, starts, n_vertices, size: int = 0, checked: bool = False) -> OrientationReport:
    """:func:`orientation_report` by the compiled kernels (core/native/mesh.c) in linear time, the
    same counts for meshes whose components are orientable: ``flat`` (H,) int32 corners, ``starts``
    (F + 1,) int32 offsets of the faces, ``size`` their one size (0: sizes differ; the kernels then
    keep each half-edge's face; ``checked``: the indices are known to lie in 0..V - 1). The walk over
    the faces runs only for an inconsistent mesh."""
    if not checked and len(flat):
        _check_indices(int(flat.max()), n_vertices, int(flat.min()))
    F, H = len(starts) - 1, len(flat)
    owner = np.empty(H if size == 0 else 0, dtype=np.int32)
    entries = np.empty(H, dtype=np.int64)
    bucket = np.zeros(n_vertices + 1, dtype=np.int32)
    counts = np.zeros(4, dtype=np.int64)
    owner = owner if size == 0 else None
    lib.pairs(n_vertices, size, flat, starts, owner, entries, bucket, counts)
    inconsistent, boundary, non_manifold, _ = (int(x) for x in counts)
    flipped, orientable = 0, True
    if inconsistent:
        adj = np.full(H, -1, dtype=np.int32)
        queue = np.empty(F, dtype=np.int32)
        parity = np.full(F, -1, dtype=np.int32)
        walk = np.zeros(3, dtype=np.int64)
        lib.walk(n_vertices, size, starts, owner, entries, bucket, adj, queue, parity, walk)
        flipped, orientable = int(walk[0]), bool(walk[1])
    return OrientationReport(F, inconsistent, flipped, flipped / F, boundary, non_manifold, orientable)


def _parent_flags(parent, f1, f2, same_dir, e1, e2, owner, sizes, n_faces, virtual) -> np.ndarray:
    """Per face, whether it and its BFS parent traverse their shared edge the same way (False at roots).

    With one polygon size the faces' half-edges form an (F, k) table of neighbours: the parent is
    found by comparing along k. Otherwise by a sorted lookup of the (face, parent) pairs."""
    step = np.zeros(n_faces, dtype=bool)
    has = parent != virtual
    if sizes.min() == sizes.max():
        k = int(sizes[0])
        nbr = np.full(n_faces * k, -1, dtype=np.int64)
        flg = np.zeros(n_faces * k, dtype=bool)
        nbr[e1], nbr[e2] = f2, f1
        flg[e1] = flg[e2] = same_dir
        nbr, flg = nbr.reshape(n_faces, k), flg.reshape(n_faces, k)
        j = np.argmax(nbr == parent[:, None], axis=1)
        step[has] = flg[np.flatnonzero(has), j[has]]
        return step
    key = np.minimum(f1, f2) * np.int64(n_faces + 1) + np.maximum(f1, f2)
    order = np.argsort(key)
    nodes = np.flatnonzero(has)
    pk = np.minimum(nodes, parent[nodes]) * np.int64(n_faces + 1) + np.maximum(nodes, parent[nodes])
    step[nodes] = same_dir[order[np.searchsorted(key[order], pk)]]
    return step
