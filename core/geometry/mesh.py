"""Mesh helpers: faces, areas, area-weighted vertex normals, the mesh check (orientation: :mod:`.orientation`).

Faces are given either as an integer array (F, k) of k-gons (k >= 3) or as a
sequence of vertex-index sequences of any length (polygons). Polygons are fan
triangulated; this is exact for the area vector of planar polygons and a good
approximation otherwise.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .. import native
from .orientation import OrientationReport, orientation_report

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
    "find_group",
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


def find_group(groups: dict, name: str, what: str):
    """The vertex group ``name`` of ``groups`` (name -> mask): as written, else the one group whose
    name differs only in case (sets of a deck are named without regard to case, as Abaqus does).

    Raises
    ------
    ValueError
        No such group (the part's groups listed), or several that differ only in case.
    """
    if name in groups:
        return groups[name]
    same = [g for g in groups if g.casefold() == str(name).casefold()]
    if len(same) == 1:
        return groups[same[0]]
    have = ", ".join(sorted(groups)) or "none"
    if same:
        raise ValueError(f"{what}: the vertex group '{name}' could be any of {', '.join(sorted(same))}; write it "
                         "as one of them")
    raise ValueError(f"{what}: unknown vertex group '{name}'; the part has: {have}")
