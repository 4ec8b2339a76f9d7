"""Mesh helpers: faces, areas, area-weighted vertex normals, orientation checks.

Faces are given either as an integer array (F, k) of k-gons (k >= 3) or as a
sequence of vertex-index sequences of any length (polygons). Polygons are fan
triangulated; this is exact for the area vector of planar polygons and a good
approximation otherwise.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, connected_components

from .. import native

__all__ = [
    "triangulate",
    "face_areas",
    "vertex_normals",
    "orientation_report",
    "OrientationReport",
    "MeshReport",
    "check_mesh",
    "size_warning",
    "PLAUSIBLE_SIZE_MM",
]

#: Largest side of a sheet-metal part that is plausible in mm (smaller or larger
#: usually means the file is in another unit).
PLAUSIBLE_SIZE_MM = (5.0, 20_000.0)


def triangulate(faces, n_vertices: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Fan-triangulate faces.

    Parameters
    ----------
    faces : array_like (F, k) of int, or sequence of sequences of int
    n_vertices : int, optional
        Number of vertices, to check indices.

    Returns
    -------
    triangles : ndarray of int, shape (T, 3)
    owner : ndarray of int, shape (T,)
        Index of the face each triangle came from.
    """
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        arr = faces
        if arr.shape[1] < 3:
            raise ValueError(f"faces need at least 3 vertices, got shape {arr.shape}")
        if not np.issubdtype(arr.dtype, np.integer):
            if not np.all(np.equal(np.mod(arr, 1), 0)):
                raise ValueError("face indices must be integers")
        arr = arr.astype(np.int64)
        k = arr.shape[1]
        if k == 3:                                   # triangles already
            tris = arr
        else:
            fan = [np.stack([arr[:, 0], arr[:, i], arr[:, i + 1]], axis=1) for i in range(1, k - 1)]
            tris = np.stack(fan, axis=1).reshape(-1, 3)
        owner = np.arange(len(arr)) if k == 3 else np.repeat(np.arange(len(arr)), k - 2)
        if k > 3 and np.any(arr[:, 3:] < 0):
            # -1 pads mixed polygon sizes (the results bundle's faces): drop the padding's triangles
            keep = np.all(tris >= 0, axis=1)
            tris, owner = tris[keep], owner[keep]
    else:
        faces = list(faces)
        if not faces:
            tris = np.zeros((0, 3), dtype=np.int64)
            owner = np.zeros(0, dtype=np.int64)
        else:
            sizes = np.array([len(f) for f in faces])
            if sizes.min() < 3:
                bad = int(np.argmax(sizes < 3))
                raise ValueError(f"face {bad} has {sizes[bad]} vertices; a face needs at least 3")
            flat = np.concatenate([np.asarray(f, dtype=np.int64) for f in faces])
            starts = np.r_[0, np.cumsum(sizes)[:-1]]
            owner = np.repeat(np.arange(len(faces)), sizes - 2)
            # corner index within its face for each triangle: 1 .. size-2
            local = np.arange(len(owner)) - np.repeat(np.r_[0, np.cumsum(sizes - 2)[:-1]], sizes - 2) + 1
            base = starts[owner]
            tris = np.stack([flat[base], flat[base + local], flat[base + local + 1]], axis=1)
    if n_vertices is not None and tris.size:
        if tris.min() < 0 or tris.max() >= n_vertices:
            raise ValueError(
                f"face indices must lie in 0..{n_vertices - 1}, found {int(tris.min())}..{int(tris.max())}"
            )
    return tris, owner


def _triangle_area_vectors(vertices, tris) -> np.ndarray:
    """Half the cross product of each triangle's edges, shape (T, 3), mm^2."""
    P = np.take(vertices, tris, axis=0)                  # (T, 3 corners, 3)
    u, w = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    out = np.empty((len(tris), 3))
    out[:, 0] = u[:, 1] * w[:, 2] - u[:, 2] * w[:, 1]      # np.cross, written out (a third faster)
    out[:, 1] = u[:, 2] * w[:, 0] - u[:, 0] * w[:, 2]
    out[:, 2] = u[:, 0] * w[:, 1] - u[:, 1] * w[:, 0]
    out *= 0.5
    return out


def _face_area_vectors(vec, owner, n_faces) -> np.ndarray:
    """Sum the triangles' area vectors (T, 3) into their faces (F, 3)."""
    if len(owner) == n_faces and np.array_equal(owner, np.arange(n_faces)):   # one triangle per face
        return vec
    return np.stack([np.bincount(owner, weights=vec[:, c], minlength=n_faces) for c in range(3)], axis=1)


def _area_sums(v, tris, owner, n_faces, small2=None):
    """The triangles' area vectors summed into their faces (F, 3) and into their corners'
    vertices (V, 3), mm^2: by the compiled kernel in one pass (the same sums, bit for bit), or numpy.

    Returns ``(faces, acc, used, degenerate)``: with ``small2`` (mm^4) also the vertices some
    triangle uses (V,) bool and the number of faces whose squared area is at most ``small2``;
    else None for both.
    """
    lib = native.area_kernel()
    if lib is None:
        vec = _triangle_area_vectors(v, tris)
        idx = tris.ravel()
        acc = np.stack([np.bincount(idx, weights=np.repeat(vec[:, c], 3), minlength=len(v))
                        for c in range(3)], axis=1)
        faces = _face_area_vectors(vec, owner, n_faces)
        if small2 is None:
            return faces, acc, None, None
        used = np.zeros(len(v), dtype=bool)
        used[idx] = True
        return faces, acc, used, int(np.count_nonzero(squared_norms(faces) <= small2))
    v = np.ascontiguousarray(v, dtype=np.float64)
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    # Fan triangulation gives every face at least one triangle, in order: as many triangles as
    # faces means triangle t is face t.
    owner = None if len(owner) == n_faces else np.ascontiguousarray(owner, dtype=np.int64)
    faces = np.zeros((n_faces, 3))
    acc = np.zeros((len(v), 3))
    used = None if small2 is None else np.zeros(len(v), dtype=np.uint8)
    degenerate = np.zeros(1, dtype=np.int64)
    lib.area_normals(tris, v, owner, faces, acc, used, -1.0 if small2 is None else float(small2),
                     None if used is None else degenerate)
    if small2 is None:
        return faces, acc, None, None
    return faces, acc, used.view(bool), int(degenerate[0])


def squared_norms(x) -> np.ndarray:
    """``(x0 x0 + x1 x1) + x2 x2`` over the last axis of ``x`` (..., 3), in the compiled kernels'
    order on every machine (einsum's order depends on its SIMD width)."""
    x0, x1, x2 = x[..., 0], x[..., 1], x[..., 2]
    return (x0 * x0 + x1 * x1) + x2 * x2


def _unit_normals(acc):
    """Unit rows of the summed area vectors (V, 3), zero where they vanish (at most 1e-12 of the
    largest), and the mask (V,) of the rows that did not; compiled or numpy, the same bits."""
    out = np.zeros_like(acc)
    lib = native.area_kernel()
    if lib is not None:
        ok = np.zeros(len(acc), dtype=np.uint8)
        acc = np.ascontiguousarray(acc, dtype=np.float64)
        lib.unit_normals(acc, out, ok)
        return out, ok.view(bool)
    norm = np.sqrt(squared_norms(acc))
    largest = float(np.max(norm)) if len(norm) else 0.0
    ok = norm > 1e-12 * max(largest, 1e-300)
    np.divide(acc, norm[:, None], out=out, where=ok[:, None])
    return out, ok


def face_areas(vertices, faces) -> np.ndarray:
    """Face areas, shape (F,), mm^2 (zero for degenerate faces)."""
    v = np.asarray(vertices, dtype=float)
    tris, owner = triangulate(faces, len(v))
    return np.sqrt(squared_norms(_area_sums(v, tris, owner, len(faces))[0]))


def vertex_normals(vertices, faces) -> np.ndarray:
    """Area-weighted unit vertex normals, shape (V, 3).

    Each face contributes its area vector (normal times area, following the
    winding of its vertices) to its vertices. Degenerate faces contribute
    nothing; a vertex no face references, or whose contributions cancel, gets
    a zero normal — :func:`check_mesh` reports such vertices.
    """
    v = np.asarray(vertices, dtype=float)
    tris, owner = triangulate(faces, len(v))
    return _unit_normals(_area_sums(v, tris, owner, len(faces))[1])[0]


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
    if isinstance(faces, np.ndarray) and faces.ndim == 2 and np.any(faces < 0):
        faces = [f[f >= 0] for f in faces.astype(np.int64)]    # -1 padding of mixed polygon sizes
    if isinstance(faces, np.ndarray) and faces.ndim == 2:
        face_list = faces.astype(np.int64)
        sizes = np.full(len(face_list), face_list.shape[1])
        flat = face_list.ravel()
    else:
        face_list = list(faces)
        sizes = np.array([len(f) for f in face_list], dtype=np.int64)
        flat = np.concatenate([np.asarray(f, dtype=np.int64) for f in face_list]) if face_list else np.zeros(0, np.int64)
    n_faces = len(sizes)
    if n_faces == 0:
        return OrientationReport(0, 0, 0, 0.0, 0, 0, True)
    if kernel is not None and max(len(flat), n_vertices) < 2**30:
        starts = np.zeros(n_faces + 1, dtype=np.int32)
        np.cumsum(sizes, out=starts[1:])
        return _orientation_native(kernel, flat.astype(np.int32), starts, n_vertices)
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


@dataclass
class MeshReport:
    """Summary of problems found in a mesh.

    Attributes
    ----------
    n_vertices, n_faces : int
    degenerate_faces : int
        Faces of (near) zero area.
    unreferenced_vertices : ndarray of int
        Vertices no face uses.
    zero_normal_vertices : ndarray of int
        Vertices that got no normal (unreferenced, or only degenerate faces).
    orientation : OrientationReport
    normals : ndarray, shape (V, 3)
        Area-weighted unit normals, as :func:`vertex_normals` gives them (computed once here).
    """

    n_vertices: int
    n_faces: int
    degenerate_faces: int
    unreferenced_vertices: np.ndarray
    zero_normal_vertices: np.ndarray
    orientation: OrientationReport
    normals: np.ndarray | None = None        # (V, 3) the area-weighted unit normals (vertex_normals)

    def problems(self) -> list[str]:
        """Human-readable list of problems (empty when the mesh is clean)."""
        out = []
        if self.degenerate_faces:
            out.append(f"{self.degenerate_faces} degenerate (zero-area) faces")
        if len(self.unreferenced_vertices):
            out.append(f"{len(self.unreferenced_vertices)} vertices used by no face")
        if len(self.zero_normal_vertices):
            out.append(f"{len(self.zero_normal_vertices)} vertices without a normal")
        o = self.orientation
        if o.non_manifold_edges:
            out.append(f"{o.non_manifold_edges} non-manifold edges (shared by more than two faces)")
        if o.inconsistent_edges:
            out.append(f"inconsistent face orientation: {o.flipped_faces} faces "
                       f"({100 * o.flipped_share:.1f}%) are wound against their neighbours")
        return out


def check_mesh(vertices, faces) -> MeshReport:
    """Inspect a mesh for empty input, NaN, degenerate faces and orientation.

    Raises
    ------
    ValueError
        For an empty mesh, no faces, non-finite coordinates or bad indices.
    """
    v = np.asarray(vertices, dtype=float)
    if v.ndim != 2 or v.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {v.shape}")
    if len(v) == 0:
        raise ValueError("the mesh is empty: it has no vertices")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"the mesh has {int((~np.isfinite(v)).any(1).sum())} vertices with NaN or infinite coordinates")
    tris, owner = triangulate(faces, len(v))
    if len(tris) == 0:
        raise ValueError("the mesh has no faces: normals (and deviations) are undefined")
    n_faces = len(faces)
    # The orientation check beside the areas and normals, on the other core: both release the GIL
    # (compiled kernels, or numpy's loops).
    with ThreadPoolExecutor(max_workers=1) as pool:
        orientation = pool.submit(orientation_report, faces, len(v))
        scale = max(float(np.ptp(v[:, c])) for c in range(3))     # per column: 8x faster than axis=0
        # once, for the areas and the normals; degenerate: area <= 1e-12 scale^2, compared squared
        _, acc, used, degenerate = _area_sums(v, tris, owner, n_faces, small2=(1e-12 * max(scale, 1e-300) ** 2) ** 2)
        normals, has_normal = _unit_normals(acc)
        zero = np.flatnonzero(~has_normal)
        orientation = orientation.result()
    return MeshReport(len(v), n_faces, degenerate, np.flatnonzero(~used), zero, orientation, normals)


def size_warning(vertices, unit_hint: str = "--unit on the command line, the scene's unit scale in Blender") -> str | None:
    """A warning when the part's size is implausible for millimetres, else None.

    A largest side under 5 mm or over 20 m as read usually means a file in
    metres (or in micrometres) read as mm: the zones would then be scaled wrongly.
    """
    v = np.asarray(vertices, dtype=float)
    if not len(v):
        return None
    side = float(np.ptp(v, axis=0).max())
    lo, hi = PLAUSIBLE_SIZE_MM
    if lo <= side <= hi:
        return None
    return (f"the part's largest side is {side:.4g} mm as read, implausible for a sheet-metal part "
            f"({lo:g} mm to {hi / 1000:g} m): is the file in another unit? ({unit_hint})")
