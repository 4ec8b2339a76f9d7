"""Fitting a scan to the part's surface: each scan point matched to its closest point on the part's
triangles (point to plane, iterated), an optional rigid registration solved jointly with the
control moves, a robust trim of outliers, and the coverage of the part by the scan.

The deformed surface point of scan point s lies on triangle t at barycentric coordinates b, so it is
``y_s(dP) = sum_i b_i (x_i + W_i dP)``: linear in dP. With its triangle's unit normal n_s, the row of
the fit is ``n_s . (W_s dP) = n_s . (m_s - y_s(0))`` with ``W_s = sum_i b_i W_i``; a rigid motion of the
scan (small rotation w about the scan's centroid, translation t) adds ``(m_s - c) x n_s . w + n_s . t``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..geometry.mesh import face_areas, triangulate


def closest_on_triangles(P, A, B, C):
    """Closest points of ``P`` (n, 3) on triangles (A, B, C) (n, 3 each), one triangle per point.

    Returns (points (n, 3), barycentric coordinates (n, 3)). Degenerate triangles give their
    closest corner or edge point.
    """
    ab, ac, ap = B - A, C - A, P - A
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = P - B
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = P - C
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    bary = np.zeros((len(P), 3))
    done = np.zeros(len(P), dtype=bool)

    def take(mask, u, v, w):
        m = mask & ~done
        bary[m] = np.column_stack([u[m] if np.ndim(u) else np.full(m.sum(), u),
                                   v[m] if np.ndim(v) else np.full(m.sum(), v),
                                   w[m] if np.ndim(w) else np.full(m.sum(), w)])
        done[m] = True

    with np.errstate(divide="ignore", invalid="ignore"):
        take((d1 <= 0) & (d2 <= 0), 1.0, 0.0, 0.0)                                   # corner A
        take((d3 >= 0) & (d4 <= d3), 0.0, 1.0, 0.0)                                  # corner B
        t = d1 / (d1 - d3)
        take((vc <= 0) & (d1 >= 0) & (d3 <= 0), 1 - t, t, 0.0)                       # edge AB
        take((d6 >= 0) & (d5 <= d6), 0.0, 0.0, 1.0)                                  # corner C
        t = d2 / (d2 - d6)
        take((vb <= 0) & (d2 >= 0) & (d6 <= 0), 1 - t, 0.0, t)                       # edge AC
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        take((va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0), 0.0, 1 - t, t)         # edge BC
        denom = va + vb + vc
        v, w = vb / denom, vc / denom
        take(np.ones(len(P), dtype=bool), 1 - v - w, v, w)                           # inside
    bary = np.nan_to_num(bary, nan=1.0 / 3.0)
    Q = bary[:, :1] * A + bary[:, 1:2] * B + bary[:, 2:] * C
    return Q, bary


class Surface:
    """The part's triangles, for closest-point queries of a scan on its deformed shape."""

    def __init__(self, faces, n_vertices, candidates: int = 8):
        self.tris, _ = triangulate(faces, n_vertices)
        self.k = int(min(candidates, len(self.tris)))

    def match(self, Y, scan):
        """Closest points of ``scan`` (S, 3) on the surface with vertices ``Y`` (V, 3).

        Returns (triangle index (S,), barycentric (S, 3), closest points (S, 3), unit normals (S, 3)).
        """
        T = self.tris
        A, B, C = Y[T[:, 0]], Y[T[:, 1]], Y[T[:, 2]]
        _, cand = cKDTree((A + B + C) / 3.0).query(scan, k=self.k)
        cand = cand.reshape(len(scan), -1)
        S, k = cand.shape
        flat = cand.ravel()
        P = np.repeat(scan, k, axis=0)
        Q, bary = closest_on_triangles(P, A[flat], B[flat], C[flat])
        d2 = np.sum((P - Q) ** 2, axis=1).reshape(S, k)
        best = np.argmin(d2, axis=1)
        pick = np.arange(S) * k + best
        tri = flat[pick]
        n = np.cross(B[tri] - A[tri], C[tri] - A[tri])
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        return tri, bary[pick], Q[pick], n


def surface_rows(W, tris, tri, bary, normals):
    """Point-to-plane rows (S, 3g) of the control moves (J-major) and W_s (S, g)."""
    Wd = W.toarray() if sp.issparse(W) else np.asarray(W)
    corners = tris[tri]                                                  # (S, 3)
    Ws = np.einsum("sc,scg->sg", bary, Wd[corners])                     # interpolated weights
    rows = (Ws[:, :, None] * normals[:, None, :]).reshape(len(tri), -1)
    return rows, Ws


def rigid_columns(scan, centre, normals):
    """Point-to-plane columns (S, 6) of a small rigid motion of the scan: rotation w, then translation t."""
    return np.column_stack([np.cross(scan - centre, normals), normals])


def rotation(w) -> np.ndarray:
    """Rotation matrix of the rotation vector ``w`` (rad), Rodrigues."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    k = np.asarray(w) / theta
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


def trim_mask(distance, noise_mm: float, floor_mm: float) -> np.ndarray:
    """Inliers: distances within max(3 robust sigmas, 3 noise, ``floor_mm``) of the surface."""
    d = np.abs(distance)
    med = float(np.median(d)) if len(d) else 0.0
    sigma = 1.4826 * float(np.median(np.abs(d - med))) if len(d) else 0.0
    return d <= max(med + 3.0 * sigma, 3.0 * noise_mm, floor_mm)


def scan_spacing(scan) -> float:
    """Median distance from a scan point to its nearest neighbour, mm."""
    if len(scan) < 2:
        return 0.0
    d, _ = cKDTree(scan).query(scan, k=2)
    return float(np.median(d[:, 1]))


@dataclass
class Coverage:
    share: float                  # of the part's area within reach of scan points
    reach_mm: float
    covered: np.ndarray           # (V,) bool


def coverage(Y, faces, scan, reach_mm) -> Coverage:
    """Share of the part's area (vertices of the deformed part ``Y``) within ``reach_mm`` of a scan point."""
    d, _ = cKDTree(scan).query(Y)
    covered = d <= reach_mm
    areas = face_areas(Y, faces)
    F = np.asarray(faces)
    sizes = (F >= 0).sum(axis=1)
    vertex_area = np.zeros(len(Y))
    for k in np.unique(sizes):                  # a third (quarter) of each face's area to each corner
        rows = F[sizes == k][:, :k]
        vertex_area += np.bincount(rows.ravel(), weights=np.repeat(areas[sizes == k] / k, k), minlength=len(Y))
    total = float(vertex_area.sum()) or 1.0
    return Coverage(float(vertex_area[covered].sum() / total), float(reach_mm), covered)
