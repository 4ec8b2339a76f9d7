"""Coordinates read from mesh files' own numbers (Blender's importers hide NaN as 0)."""

import base64
import json
import struct

import numpy as np
import pytest

from core.geometry import mesh_files
from core.geometry.mesh_files import check_finite, read_coordinates

V = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 5.0, 0.0], [10.0, 5.0, 2.5]])
F = np.array([[0, 1, 2], [1, 3, 2]])


def gltf_doc(points, uri):
    blob = np.asarray(points, dtype="<f4").tobytes()
    doc = {"asset": {"version": "2.0"},
           "buffers": [{"byteLength": len(blob)} if uri is None else {"byteLength": len(blob), "uri": uri(blob)}],
           "bufferViews": [{"buffer": 0, "byteLength": len(blob)}],
           "accessors": [{"bufferView": 0, "componentType": 5126, "count": len(points), "type": "VEC3"}],
           "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}]}
    return doc, blob


def write_all(tmp_path, points):
    p = np.asarray(points, dtype=float)
    files = {}
    doc, _ = gltf_doc(p, lambda b: "data:application/octet-stream;base64," + base64.b64encode(b).decode())
    (tmp_path / "a.gltf").write_text(json.dumps(doc))
    files["a.gltf"] = p
    doc, blob = gltf_doc(p, None)
    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    body = struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
    (tmp_path / "b.glb").write_bytes(b"glTF" + struct.pack("<II", 2, 12 + len(body)) + body)
    files["b.glb"] = p
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(p)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(F)}\n"
              "property list uchar int vertex_indices\nend_header\n").encode()
    faces = b"".join(struct.pack("<B3i", 3, *f) for f in F)
    (tmp_path / "c.ply").write_bytes(header + p.astype("<f4").tobytes() + faces)
    files["c.ply"] = p
    lines = ["solid s"]
    for f in F:
        lines += ["facet normal 0 0 1", "outer loop"] + [f"vertex {x} {y} {z}" for x, y, z in p[f]] + \
                 ["endloop", "endfacet"]
    (tmp_path / "d.stl").write_text("\n".join(lines + ["endsolid s"]) + "\n")
    files["d.stl"] = p[F.ravel()]
    return files


def test_coordinates_are_read_as_the_file_stores_them(tmp_path):
    for name, expected in write_all(tmp_path, V).items():
        np.testing.assert_allclose(read_coordinates(tmp_path / name), expected, err_msg=name)
        check_finite(tmp_path / name)                       # finite: no error


def test_non_finite_coordinates_are_named(tmp_path):
    bad = V.copy()
    bad[2, 1] = np.nan
    bad[3, 0] = -np.inf
    for name in write_all(tmp_path, bad):
        count = 3 if name.endswith(".stl") else 2           # STL stores corners: vertex 2 is in both triangles
        with pytest.raises(ValueError, match=rf"{name}: {count} .* NaN or infinite coordinates; the first is"):
            check_finite(tmp_path / name)


def test_coordinates_beyond_float32_are_refused_not_read_as_zero(tmp_path):
    """1e39 is finite in the file's float64 text but no float32 (Blender's meshes) holds it."""
    big = V.copy()
    big[1, 2] = 1e39
    (tmp_path / "big.obj").write_text("".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in big)
                                      + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F))
    with pytest.raises(ValueError, match=r"big.obj: 1 vertex has coordinates beyond 3.4e\+38.*the first is vertex 1"):
        check_finite(tmp_path / "big.obj")


def test_own_coordinates_give_each_vertex_the_file_s_float64_numbers():
    rng = np.random.default_rng(3)
    xyz = rng.uniform(-1.0, 1.0, (200, 3)) + [1999.0747383556, -812.3456789012, 1043.2109876543]
    order = rng.permutation(len(xyz))
    co32 = xyz[order].astype(np.float32)                      # what Blender holds, in its own order
    got = mesh_files.own_coordinates(co32, xyz)
    assert np.array_equal(got, xyz[order])
    assert np.max(np.abs(co32 - xyz[order])) > 1e-5           # what the float32 image loses
    corners = xyz[rng.integers(0, len(xyz), (300, 3))].reshape(-1, 3)     # STL: every corner of every facet
    used = np.unique(corners, axis=0)
    assert np.array_equal(mesh_files.own_coordinates(used.astype(np.float32), corners), used)
    moved = co32.copy()
    moved[7, 0] += 0.5                                        # edited in Blender since: no longer the file's
    assert mesh_files.own_coordinates(moved, xyz) is None
    twin = np.vstack([xyz, xyz[:1] + [1e-9, 0.0, 0.0]])       # two rows of the file with one float32 image
    assert mesh_files.own_coordinates(co32, twin) is None
    assert mesh_files.own_coordinates(co32[:0], xyz) is None
