"""Mesh files and decks written out plainly (binary STL, OBJ, a Nastran small-field deck)."""

import struct
from pathlib import Path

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


def write_gltf(path, vertices, faces):
    """A glTF 2.0 file (.gltf, the buffer embedded) of a triangle mesh; coordinates as given (glTF
    reads them as metres, Y up)."""
    import base64
    import json
    pos = np.asarray(vertices, dtype="<f4").tobytes()
    idx = np.asarray(faces, dtype="<u4").ravel().tobytes()
    blob = pos + idx
    uri = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    v = np.asarray(vertices, dtype=np.float32)
    doc = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
           "buffers": [{"byteLength": len(blob), "uri": uri}],
           "bufferViews": [{"buffer": 0, "byteLength": len(pos), "target": 34962},
                           {"buffer": 0, "byteOffset": len(pos), "byteLength": len(idx), "target": 34963}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(v), "type": "VEC3",
                          "min": v.min(axis=0).tolist(), "max": v.max(axis=0).tolist()},
                         {"bufferView": 1, "componentType": 5125, "count": int(np.size(faces)), "type": "SCALAR"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}]}
    Path(path).write_text(json.dumps(doc))
