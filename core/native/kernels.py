"""Typed wrappers of the compiled exports: each checks the dtype, shape, contiguity and
writability of the arrays it is given and raises :class:`KernelArgumentError` (a ``ValueError``,
never an ``assert``: asserts vanish under ``python -O``) before any address reaches C. Index
values are checked where the callers do not already (the rejection's redraws); the mesh kernels'
corner indices are checked once by their caller.

The loader (:mod:`.loader`) sets every export's C signature from its table
(:data:`.loader.EXPORTS`); these wrappers add what ctypes cannot check: that a pointer points at
an array of the size and type the kernel will read or write. The Monte Carlo's fold and fused
tile kernels are wrapped where they are called (:mod:`core.analysis.tile_reductions`, which Dask
workers receive by value), with the same checks taken once per plan, not once per tile.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["KernelArgumentError", "pointer", "AreaKernels", "OrientKernels", "TensorKernel", "RejectKernels"]


class KernelArgumentError(ValueError):
    """An array handed to a compiled kernel is not what the kernel reads or writes."""


def pointer(name: str, a, dtype, shape=None, writable: bool = False, optional: bool = False) -> int | None:
    """The address of array ``a`` after checking it, or None for an optional argument given as None.

    Parameters
    ----------
    name : str
        The argument's name, for the error.
    dtype : numpy dtype
        What the kernel reads (no conversion is made: a copy would not receive the kernel's writes).
    shape : tuple of int or None, optional
        The exact shape; ``None`` in an entry accepts any length on that axis.
    writable : bool
        The kernel writes into ``a``.
    """
    if a is None:
        if optional:
            return None
        raise KernelArgumentError(f"{name}: an array is required")
    if not isinstance(a, np.ndarray):
        raise KernelArgumentError(f"{name}: a numpy array is required, got {type(a).__name__}")
    if a.dtype != np.dtype(dtype):
        raise KernelArgumentError(f"{name}: dtype {a.dtype}, the kernel reads {np.dtype(dtype)}")
    if not a.flags.c_contiguous:
        raise KernelArgumentError(f"{name}: the kernel reads C-contiguous arrays")
    if writable and not a.flags.writeable:
        raise KernelArgumentError(f"{name}: the kernel writes into it, but it is read-only")
    if shape is not None and (len(shape) != a.ndim or any(s is not None and s != n for s, n in zip(shape, a.shape))):
        raise KernelArgumentError(f"{name}: shape {a.shape}, the kernel needs {shape}")
    return a.ctypes.data


@dataclass(frozen=True)
class AreaKernels:
    """``pse_area_normals`` and ``pse_unit_normals`` (core/native/mesh.c)."""

    lib: object

    def area_normals(self, tris, v, owner, faces, acc, used, small2: float, degenerate) -> None:
        """Triangles' area vectors summed into ``faces`` (F, 3) and ``acc`` (V, 3), float64 mm^2.

        ``tris`` (T, 3) int64, ``v`` (V, 3) float64, ``owner`` (T,) int64 or None (triangle t is
        face t), ``used`` (V,) uint8 or None, ``degenerate`` (1,) int64 or None (with ``used``);
        ``small2`` < 0 skips the degenerate count.
        """
        T, V, F = len(tris), len(v), len(faces)
        args = (pointer("tris", tris, np.int64, (T, 3)), pointer("v", v, np.float64, (V, 3)),
                pointer("owner", owner, np.int64, (T,), optional=True),
                pointer("faces", faces, np.float64, (F, 3), writable=True),
                pointer("acc", acc, np.float64, (V, 3), writable=True),
                pointer("used", used, np.uint8, (V,), writable=True, optional=True))
        deg = pointer("degenerate", degenerate, np.int64, (1,), writable=True, optional=True)
        self.lib.pse_area_normals(T, *args, F, float(small2), deg)

    def unit_normals(self, acc, out, ok) -> None:
        """Unit rows of ``acc`` (V, 3) float64 into ``out`` (V, 3); ``ok`` (V,) uint8 where they exist."""
        V = len(acc)
        self.lib.pse_unit_normals(V, pointer("acc", acc, np.float64, (V, 3)),
                                  pointer("out", out, np.float64, (V, 3), writable=True),
                                  pointer("ok", ok, np.uint8, (V,), writable=True))


@dataclass(frozen=True)
class OrientKernels:
    """``pse_orient_pairs`` and ``pse_orient_walk`` (core/native/mesh.c): the orientation check."""

    lib: object

    def pairs(self, n_vertices: int, size: int, flat, starts, owner, entries, bucket, counts) -> None:
        """Pair the half-edges of the faces ``starts`` (F + 1,) int32 over ``flat`` (H,) int32
        corners in 0..V - 1; ``owner`` (H,) int32 or None (one face size), ``entries`` (H,) int64,
        ``bucket`` (V + 1,) int32 zeros, ``counts`` (4,) int64 zeros. The corners' range is the
        caller's to check (:func:`core.geometry.orientation.orientation_report` does, once, with
        the message a user reads): a second pass here would cost the mesh phase a tenth."""
        H, F = len(flat), len(starts) - 1
        self.lib.pse_orient_pairs(F, n_vertices, size, pointer("flat", flat, np.int32, (H,)),
                                  pointer("starts", starts, np.int32, (F + 1,)),
                                  pointer("owner", owner, np.int32, (H,), writable=True, optional=True),
                                  pointer("entries", entries, np.int64, (H,), writable=True),
                                  pointer("bucket", bucket, np.int32, (n_vertices + 1,), writable=True),
                                  pointer("counts", counts, np.int64, (4,), writable=True))

    def walk(self, n_vertices: int, size: int, starts, owner, entries, bucket, adj, queue, parity, walk) -> None:
        """The walk over an inconsistent mesh's faces after :meth:`pairs` (its arrays, plus ``adj``
        (H,) int32, ``queue`` and ``parity`` (F,) int32, ``walk`` (3,) int64)."""
        H, F = len(entries), len(starts) - 1
        self.lib.pse_orient_walk(F, n_vertices, size, pointer("starts", starts, np.int32, (F + 1,)),
                                 pointer("owner", owner, np.int32, (H,), optional=True),
                                 pointer("entries", entries, np.int64, (H,)),
                                 pointer("bucket", bucket, np.int32, (n_vertices + 1,)),
                                 pointer("adj", adj, np.int32, (H,), writable=True),
                                 pointer("queue", queue, np.int32, (F,), writable=True),
                                 pointer("parity", parity, np.int32, (F,), writable=True),
                                 pointer("walk", walk, np.int64, (3,), writable=True))


@dataclass(frozen=True)
class TensorKernel:
    """``pse_tensor3`` (core/native/basis.c): the dense tensor product of three 1-D bases."""

    lib: object

    def __call__(self, lo: int, hi: int, bu, bv, bw, out, work) -> None:
        """Rows ``lo:hi`` of ``out`` (N, l m k) float64 from the rows ``bu`` (N, l), ``bv`` (N, m),
        ``bw`` (N, k) float64; ``work`` (m k,) float64 is this call's own (threads fill disjoint rows)."""
        n, l = bu.shape
        m, k = bv.shape[1], bw.shape[1]
        if not 0 <= lo <= hi <= n:
            raise KernelArgumentError(f"rows {lo}..{hi} do not lie in 0..{n}")
        self.lib.pse_tensor3(lo, hi, l, m, k, pointer("bu", bu, np.float64, (n, l)),
                             pointer("bv", bv, np.float64, (n, m)), pointer("bw", bw, np.float64, (n, k)),
                             pointer("out", out, np.float64, (n, l * m * k), writable=True),
                             pointer("work", work, np.float64, (m * k,), writable=True))


@dataclass(frozen=True)
class RejectKernels:
    """``pse_reject_scale`` and ``pse_reject_replace`` (core/native/sampling.c): the truncated
    Gaussian's rejection passes over a block numpy drew."""

    lib: object

    def scale(self, Z, sigma3, limit: float, idx) -> int:
        """Scale ``Z`` (n, g, 3) float64 by ``sigma3`` (3 g,) in place; the flat indices of the points
        outside the ball go to ``idx`` (at least n g int64). Returns how many."""
        n, g = Z.shape[0], Z.shape[1]
        if len(idx) < n * g:
            raise KernelArgumentError(f"idx: room for {n * g} indices is needed, it has {len(idx)}")
        return int(self.lib.pse_reject_scale(n, g, pointer("Z", Z, np.float64, (n, g, 3), writable=True),
                                             pointer("sigma3", sigma3, np.float64, (3 * g,)), float(limit),
                                             pointer("idx", idx, np.int64, (None,), writable=True)))

    def replace(self, count: int, idx, fresh, Z, sigma3, limit: float) -> int:
        """One round of redraws: the ``count`` points ``idx[:count]`` take ``fresh`` (count, 3)
        scaled; those outside again move to the front of ``idx``. Returns how many."""
        n, g = Z.shape[0], Z.shape[1]
        if count > len(idx):
            raise KernelArgumentError(f"count {count} is more than idx holds ({len(idx)})")
        if count and (idx[:count].min() < 0 or idx[:count].max() >= n * g):
            raise KernelArgumentError(f"idx: point indices must lie in 0..{n * g - 1}")
        return int(self.lib.pse_reject_replace(count, pointer("idx", idx, np.int64, (None,), writable=True),
                                               pointer("fresh", fresh, np.float64, (count, 3)),
                                               pointer("Z", Z, np.float64, (n, g, 3), writable=True), g,
                                               pointer("sigma3", sigma3, np.float64, (3 * g,)), float(limit)))
