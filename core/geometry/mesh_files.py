"""The vertex coordinates of mesh files, read from the files' own numbers.

Blender's importers turn NaN and infinite coordinates into 0 without a word,
so a study would run on another part. :func:`check_finite` reads the
coordinates of STL (binary and ASCII), OBJ, PLY (ASCII and binary) and glTF
(.gltf with its buffers, .glb) itself and raises a ``ValueError`` that names
how many vertices are not finite and the first of them.

Blender holds coordinates in float32, which at car-body positions (2000 mm)
rounds them by up to 1e-4 mm. :func:`own_coordinates` gives back each vertex's
coordinates as the file writes them (float64 for OBJ, ASCII STL and PLY, binary
PLY of doubles), matched through their float32 image.
"""

from __future__ import annotations

import base64
import hashlib
import json
import re
import struct
from pathlib import Path

import numpy as np

__all__ = ["read_coordinates", "check_finite", "own_coordinates", "face_notes", "FORMATS"]

FORMATS = (".stl", ".obj", ".ply", ".gltf", ".glb")

#: The largest coordinate Blender stores (its meshes are float32).
FLOAT32_MAX = float(np.finfo(np.float32).max)
_FLOAT = r"[-+]?(?:nan|inf(?:inity)?|\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)"


def unreadable_rows(xyz):
    """``(mask (N,), problem)`` for the rows of ``xyz`` (N, 3) Blender cannot hold: NaN or infinite
    coordinates, then coordinates beyond float32 (which it would read as 0 or infinity)."""
    with np.errstate(invalid="ignore"):
        return ((~np.isfinite(xyz).all(axis=1), "NaN or infinite coordinates"),
                (np.abs(xyz).max(axis=1) > FLOAT32_MAX,
                 f"coordinates beyond {FLOAT32_MAX:.3g}, more than Blender's float32 can hold"))


def check_finite(path) -> None:
    """Raise ``ValueError`` when a vertex of the mesh file has a NaN or infinite coordinate, or one
    beyond what Blender stores (float32: a larger number would be read as 0 or infinity)."""
    path = Path(path)
    xyz = read_coordinates(path)
    if xyz is None or not len(xyz):
        return
    stl = path.suffix.lower() == ".stl"
    what, many = ("triangle corner", "triangle corners") if stl else ("vertex", "vertices")
    for bad, problem in unreadable_rows(xyz):
        if bad.any():
            i, n = int(np.argmax(bad)), int(bad.sum())
            raise ValueError(f"{path.name}: {n} {many if n > 1 else what} {'have' if n > 1 else 'has'} {problem}; "
                             f"the first is {what} {i} ({', '.join(f'{c:g}' for c in xyz[i])}). Blender's importer "
                             "would read them as 0 and the study would run on another part: fix the file")


def own_coordinates(co32, xyz) -> np.ndarray | None:
    """The file's own coordinates (V, 3) float64 of the vertices ``co32`` (V, 3) Blender read from it.

    Each vertex is matched to the file's rows whose float32 rounding it is (bit for bit). None
    when some vertex matches none (moved since, or the importer transformed the file), or when
    rows that differ in the file round to the same float32 (which one a vertex is cannot be told).

    Parameters
    ----------
    co32 : ndarray (V, 3) float32
        The coordinates Blender holds, in file units.
    xyz : ndarray (N, 3) float64
        :func:`read_coordinates` of the file (STL: triangle corners, so N = 3 x triangles).
    """
    xyz = np.asarray(xyz, dtype=float).reshape(-1, 3)
    image = np.ascontiguousarray(xyz, dtype=np.float32).view(np.int32).reshape(-1, 3)
    held = np.ascontiguousarray(co32, dtype=np.float32).view(np.int32).reshape(-1, 3)
    if not len(xyz) or not len(held):
        return None
    keys, inverse = np.unique(np.vstack([image, held]), axis=0, return_inverse=True)
    inverse = inverse.ravel()
    of_file, of_vertex = inverse[:len(xyz)], inverse[len(xyz):]
    value = np.full((len(keys), 3), np.nan)
    value[of_file] = xyz
    found = np.zeros(len(keys), dtype=bool)
    found[of_file] = True
    if not found[of_vertex].all() or not np.array_equal(value[of_file], xyz):
        return None
    return value[of_vertex]


def face_notes(path) -> list:
    """What Blender's importer drops of an OBJ's faces without a word, in words: faces that refer to
    a vertex the file does not have (an index beyond its vertices, or 0)."""
    path = Path(path)
    if path.suffix.lower() != ".obj":
        return []
    count, bad, first = 0, 0, None
    for n, line in enumerate(path.read_bytes().decode("utf-8", "replace").splitlines(), start=1):
        if line.startswith(("v ", "v\t")):
            count += 1
        elif line.startswith(("f ", "f\t")):
            try:
                refs = [int(w.split("/")[0]) for w in line.split()[1:]]
            except ValueError:
                refs = [0]
            # negative indices count back from the vertices read so far
            if any(r == 0 or r > count or -r > count for r in refs):
                bad += 1
                first = first or n
    if not bad:
        return []
    return [f"{bad} {'faces refer' if bad > 1 else 'face refers'} to vertices the file does not have (the "
            f"first on line {first}): Blender's importer leaves {'them' if bad > 1 else 'it'} out"]


#: The last file's coordinates, by its contents' digest: checking a file before Blender imports it
#: and matching its vertices after ask for the same file, and parsing a large OBJ takes seconds
#: (hashing it, milliseconds).
_READ = {}


def read_coordinates(path) -> np.ndarray | None:
    """Vertex coordinates (N, 3) as the file stores them (STL: triangle corners), or None for other
    formats. A read-only array (the last file read is kept)."""
    path = Path(path)
    data = path.read_bytes()
    key = (path.suffix.lower(), hashlib.blake2b(data, digest_size=16).digest())
    if key not in _READ:
        xyz = _parse(path, data)
        if xyz is not None:
            xyz.setflags(write=False)
        _READ.clear()
        _READ[key] = xyz
    return _READ[key]


def _parse(path: Path, data: bytes) -> np.ndarray | None:
    ext = path.suffix.lower()
    if ext == ".stl":
        return _stl(data)
    if ext == ".obj":
        return _obj(data)
    if ext == ".ply":
        return _ply(data)
    if ext == ".glb":
        return _glb(data)
    if ext == ".gltf":
        return _gltf(json.loads(data.decode("utf-8", "replace")), path.parent, None)
    return None


def _stl(data: bytes):
    if len(data) >= 84:
        n = struct.unpack_from("<I", data, 80)[0]
        if 84 + 50 * n == len(data):
            rec = np.frombuffer(data, dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")],
                                count=n, offset=84)
            return rec["v"].reshape(-1, 3).astype(float)
    text = data.decode("ascii", "replace")
    rows = re.findall(rf"vertex\s+({_FLOAT})\s+({_FLOAT})\s+({_FLOAT})", text, flags=re.IGNORECASE)
    return np.array(rows, dtype=float).reshape(-1, 3)


def _obj(data: bytes):
    rows = []
    for line in data.decode("utf-8", "replace").splitlines():
        if line.startswith("v ") or line.startswith("v\t"):
            parts = line.split()[1:4]
            rows.append([_to_float(p) for p in parts] + [np.nan] * (3 - len(parts)))
    return np.array(rows, dtype=float).reshape(-1, 3)


def _to_float(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        return float("nan")


_PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
              "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
              "float": "f4", "float32": "f4", "double": "f8", "float64": "f8"}


def _ply(data: bytes):
    end = data.find(b"end_header")
    if end < 0:
        return None
    header = data[:end].decode("ascii", "replace").splitlines()
    body = data[data.index(b"\n", end) + 1:]
    fmt, elements, current = "ascii", [], None
    for line in header:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            current = (words[1], int(words[2]), [])
            elements.append(current)
        elif words[0] == "property" and current is not None:
            current[2].append(words[1:])
    if not elements or elements[0][0] != "vertex":
        return None                      # vertices not first: leave it to the importer
    name, count, props = elements[0]
    if any(p[0] == "list" for p in props):
        return None
    names = [p[-1] for p in props]
    if not {"x", "y", "z"} <= set(names):
        return None
    cols = [names.index(c) for c in "xyz"]
    if fmt == "ascii":
        lines = body.decode("ascii", "replace").splitlines()[:count]
        table = np.array([[_to_float(w) for w in ln.split()[:len(props)]] for ln in lines], dtype=float)
        return table[:, cols] if table.size else np.zeros((0, 3))
    order = "<" if fmt == "binary_little_endian" else ">"
    dtype = np.dtype([(n, order + _PLY_TYPES[p[0]]) for n, p in zip(names, props)])
    rec = np.frombuffer(body, dtype=dtype, count=count)
    return np.column_stack([rec[c].astype(float) for c in "xyz"])


def _glb(data: bytes):
    if len(data) < 20 or data[:4] != b"glTF":
        return None
    offset, doc, binary = 12, None, None
    while offset + 8 <= len(data):
        length, kind = struct.unpack_from("<II", data, offset)
        chunk = data[offset + 8: offset + 8 + length]
        if kind == 0x4E4F534A:
            doc = json.loads(chunk.decode("utf-8", "replace"))
        elif kind == 0x004E4942:
            binary = chunk
        offset += 8 + length
    return None if doc is None else _gltf(doc, None, binary)


def _gltf(doc: dict, folder, binary):
    """POSITION accessors of every mesh primitive (float vec3), concatenated."""
    buffers = []
    for buf in doc.get("buffers", []):
        uri = buf.get("uri")
        if uri is None:
            buffers.append(binary or b"")
        elif uri.startswith("data:"):
            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        elif folder is not None and (folder / uri).is_file():
            buffers.append((folder / uri).read_bytes())
        else:
            buffers.append(b"")
    out = []
    for mesh in doc.get("meshes", []):
        for prim in mesh.get("primitives", []):
            a = prim.get("attributes", {}).get("POSITION")
            if a is None:
                continue
            acc = doc["accessors"][a]
            if acc.get("componentType") != 5126 or acc.get("type") != "VEC3" or "bufferView" not in acc:
                continue
            view = doc["bufferViews"][acc["bufferView"]]
            raw = buffers[view["buffer"]]
            start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
            stride = view.get("byteStride", 12)
            n = acc["count"]
            if start + stride * (n - 1) + 12 > len(raw):
                continue
            arr = np.ndarray((n, 3), dtype="<f4", buffer=raw, offset=start, strides=(stride, 4))
            out.append(arr.astype(float))
    return np.vstack(out) if out else np.zeros((0, 3))
