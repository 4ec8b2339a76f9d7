"""Mesh files and decks written out plainly (binary STL, OBJ, a Nastran small-field deck)."""

import struct

import numpy as np


def write_stl(path, vertices, faces):
    """Binary STL, written out plainly."""
    tri = vertices[faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    rec = np.zeros(len(faces), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["n"], rec["v"] = n, tri
    with open(path, "wb") as fh:
        fh.write(b"\0" * 80 + struct.pack("<I", len(faces)))
        fh.write(rec.tobytes())


def write_obj(path, vertices, faces):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    path.write_text("\n".join(lines) + "\n")


def bdf_deck(vertices, quads, tris):
    """Nastran small-field deck, written out plainly."""
    f8 = lambda x: f"{x:<8.3f}"[:8]  # noqa: E731
    lines = ["BEGIN BULK"]
    for i, (x, y, z) in enumerate(vertices, 1):
        lines.append(f"{'GRID':<8}{i:<8}{'':<8}{f8(x)}{f8(y)}{f8(z)}")
    e = 1
    for q in quads:
        lines.append(f"{'CQUAD4':<8}{e:<8}{1:<8}" + "".join(f"{n + 1:<8}" for n in q))
        e += 1
    for t in tris:
        lines.append(f"{'CTRIA3':<8}{e:<8}{1:<8}" + "".join(f"{n + 1:<8}" for n in t))
        e += 1
    lines.append("ENDDATA")
    return "\n".join(lines) + "\n"
