"""Test parts made from numpy alone (shared by the engine and add-on tests)."""

import numpy as np


def t_joint_part(n=13, fin_rows=5):
    """A 120 x 60 mm web (z = 0, quads) with a 20 mm fin standing on its middle line x = 60:
    every fin edge on that line is shared by three faces (two web quads and one fin quad)."""
    xs, ys = np.linspace(0, 120, n), np.linspace(0, 60, 7)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    web = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(X.size).reshape(X.shape)
    quads = [[idx[i, j], idx[i + 1, j], idx[i + 1, j + 1], idx[i, j + 1]]
             for i in range(n - 1) for j in range(len(ys) - 1)]
    mid = n // 2
    zs = np.linspace(0, 20, fin_rows)[1:]
    fin = np.array([[60.0, y, z] for z in zs for y in ys])
    fidx = np.vstack([idx[mid], len(web) + np.arange(len(fin)).reshape(len(zs), len(ys))])
    quads += [[fidx[a, j], fidx[a, j + 1], fidx[a + 1, j + 1], fidx[a + 1, j]]
              for a in range(len(zs)) for j in range(len(ys) - 1)]
    return np.vstack([web, fin]), np.array(quads)


def grid_sheet(n=12, size=60.0):
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, 0.6 * size, n), indexing="ij")
    z = 2.0 * np.sin(x / size * np.pi)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    return V, quads[: len(quads) // 2], np.concatenate([quads[len(quads) // 2:][:, [0, 1, 2]],
                                                         quads[len(quads) // 2:][:, [0, 2, 3]]])
