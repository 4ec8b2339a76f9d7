"""Variants out to CAE and CAD: ``cli.py export STUDY --format F``. A deck study
exports its own deck with only the node coordinates replaced (node IDs and every other line kept
byte for byte); STL / PLY / OBJ keep the study's vertex order; csv lists the moves and deviations."""

import os
import struct
import subprocess
import sys

import bpy
import numpy as np
import pytest
from addon_helpers import ROOT, ext, key_coordinates

CLI = ROOT / "pse_addon" / "cli.py"
PRESET = ROOT / "presets" / "hinge_plate_six_sigma.toml"
core = ext("core")


def cli(*args, cwd):
    env = {k: v for k, v in os.environ.items() if k != "BLENDER_USER_RESOURCES"}
    return subprocess.run([sys.executable, str(CLI), *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def sheet(n=12, size=80.0):
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, 0.6 * size, n), indexing="ij")
    V = np.column_stack([x.ravel(), y.ravel(), (2.0 * np.sin(x / size * np.pi)).ravel()])
    idx = np.arange(n * n).reshape(n, n)
    quads = np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], axis=-1).reshape(-1, 4)
    half = len(quads) // 2
    tris = np.concatenate([quads[half:][:, [0, 1, 2]], quads[half:][:, [0, 2, 3]]])
    return V, quads[:half], tris


def abaqus_deck(V, quads, tris, ids, eol="\r\n"):
    L = ["*HEADING", "export test panel", "** comment: keep me", "*NODE, NSET=ALL"]
    L += [f"{i}, {x:.4f}, {y:.4f}, {z:.4f}" for i, (x, y, z) in zip(ids, V)]
    L += ["99999, 500.0, 500.0, 500.0", "*ELEMENT, TYPE=S4R, ELSET=SKIN"]
    e = 1
    for q in quads:
        L.append(f"{e}, " + ", ".join(str(ids[k]) for k in q))
        e += 1
    L.append("*ELEMENT, TYPE=S3, ELSET=SKIN")
    for t in tris:
        L.append(f"{e}, " + ", ".join(str(ids[k]) for k in t))
        e += 1
    L += ["*SHELL SECTION, ELSET=SKIN, MATERIAL=STEEL", "1.2", "*MATERIAL, NAME=STEEL", "*ELASTIC",
          "210000., 0.3", "*BOUNDARY", f"{ids[0]}, 1, 6", "*STEP", "*STATIC", "*END STEP"]
    return eol.join(L) + eol


def nastran_deck(V, quads, tris, ids, style):
    f8 = lambda x: f"{x:<8.3f}"[:8]  # noqa: E731
    L = ["$ export test panel", "SOL 101", "CEND", "BEGIN BULK", "PSHELL  1       1       1.2", "MAT1    1       210000.         0.3"]
    for i, (x, y, z) in zip(ids, V):
        if style == "free":
            L.append(f"GRID,{i},,{x:.4f},{y:.4f},{z:.4f}")
        elif style == "large":
            L += [f"GRID*   {i:<16d}{'':<16s}{x:>16.6f}{y:>16.6f}", f"*       {z:>16.6f}"]
        else:
            L.append(f"{'GRID':<8}{i:<8}{'':<8}{f8(x)}{f8(y)}{f8(z)}")
    e = 1
    for q in quads:
        L.append(f"{'CQUAD4':<8}{e:<8}{1:<8}" + "".join(f"{ids[k]:<8}" for k in q))
        e += 1
    for t in tris:
        L.append(f"{'CTRIA3':<8}{e:<8}{1:<8}" + "".join(f"{ids[k]:<8}" for k in t))
        e += 1
    L += ["SPC1    1       123456  " + f"{ids[0]:<8}", "ENDDATA"]
    return "\n".join(L) + "\n"


def node_lines(lines, fmt):
    """Indices of node lines (an independent reading: Abaqus *NODE data, Nastran GRID and GRID* cards)."""
    out, in_nodes = set(), False
    for i, line in enumerate(lines):
        s = line.strip()
        if fmt == "abaqus":
            if s.startswith("*") and not s.startswith("**"):
                in_nodes = s.upper().startswith("*NODE")
            elif in_nodes and s:
                out.add(i)
        elif s.upper().startswith("GRID"):
            out.add(i)
            if s.upper().startswith("GRID*"):
                out.add(i + 1)
    return out


def node_ids_in(lines, fmt):
    ids = []
    for i in sorted(node_lines(lines, fmt)):
        s = lines[i]
        if fmt == "abaqus":
            ids.append(int(s.split(",")[0]))
        elif s.startswith("GRID,"):
            ids.append(int(s.split(",")[1]))
        elif s.startswith("GRID"):
            ids.append(int(s[8:24] if s.startswith("GRID*") else s[8:16]))
    return ids


def expected_shapes(study):
    b = core.load_study(study)
    W = b.envelope.weights(b.vertices, outside="clamp")
    return b, {q: b.vertices + W @ b.displacements[q - 1] for q in range(1, len(b.displacements) + 1)}


@pytest.mark.main_blender_only        # the command line and the engine only
@pytest.mark.parametrize("kind", ["inp", "bdf-small", "bdf-free", "bdf-large"])
def test_a_deck_exports_as_itself_with_new_coordinates(tmp_path, kind):
    import meshio
    V, quads, tris = sheet()
    ids = 1000 + 3 * np.arange(len(V))               # IDs that are not 1..N
    fmt = "abaqus" if kind == "inp" else "nastran"
    name = "panel.inp" if kind == "inp" else "panel.bdf"
    text = abaqus_deck(V, quads, tris, ids) if kind == "inp" else nastran_deck(V, quads, tris, ids, kind[4:])
    (tmp_path / name).write_bytes(text.encode("latin-1"))
    run = cli("run", str(PRESET), "--mesh", name, "--out", "res", "--no-render", "--samples", "200",
              "--variants", "5", cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    ext_ = "inp" if kind == "inp" else "bdf"
    out = cli("export", "res", "--format", ext_, "--variants", "1-2,5", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    folder = tmp_path / f"res_{ext_}"
    assert sorted(p.name for p in folder.iterdir() if not p.name.startswith(".")) == \
        [f"nominal.{ext_}", f"variant_0001.{ext_}", f"variant_0002.{ext_}", f"variant_0005.{ext_}"]
    bundle, shapes = expected_shapes(tmp_path / "res")
    original = text.splitlines(keepends=True)
    keep = [ln for i, ln in enumerate(original) if i not in node_lines(original, fmt)]
    for q in (1, 2, 5):
        path = folder / f"variant_{q:04d}.{ext_}"
        lines = path.read_bytes().decode("latin-1").splitlines(keepends=True)
        assert [ln for i, ln in enumerate(lines) if i not in node_lines(lines, fmt)] == keep   # byte for byte
        assert node_ids_in(lines, fmt) == ([*ids.tolist(), 99999] if kind == "inp" else ids.tolist())
        m = meshio.read(str(path), file_format=fmt)
        pts = np.asarray(m.points)[: len(V)]            # the shell nodes, in deck order
        np.testing.assert_allclose(pts, shapes[q], atol=1e-6, rtol=0)
    if kind == "inp":
        lines = (folder / "variant_0001.inp").read_bytes().decode("latin-1").splitlines(keepends=True)
        assert "99999, 500.0, 500.0, 500.0\r\n" in lines        # a node no shell uses: untouched


@pytest.mark.main_blender_only        # the command line and the engine only
def test_a_deck_at_car_body_coordinates_keeps_its_float64_nodes(tmp_path):
    """Nodes near 2000 mm written with 13 digits: the study keeps them in float64 from the deck (a
    float32 image would round them by up to 1e-4 mm), the nominal exports byte for byte as the
    source, and each variant's nodes are the source's coordinates + W dP within 1e-9 mm."""
    V, quads, tris = sheet()
    V = V + np.array([1999.0747383556, -812.3456789012, 1043.2109876543])
    ids = 1000 + 3 * np.arange(len(V))
    lines = ["*HEADING", "car-body panel", "*NODE, NSET=ALL"]
    lines += [f"{i}, {x:.10f}, {y:.10f}, {z:.10f}" for i, (x, y, z) in zip(ids, V)]
    lines += ["*ELEMENT, TYPE=S4R, ELSET=SKIN"] + [f"{e + 1}, " + ", ".join(str(ids[k]) for k in q)
                                                  for e, q in enumerate(quads)]
    lines += ["*ELEMENT, TYPE=S3, ELSET=SKIN"] + [f"{len(quads) + e + 1}, " + ", ".join(str(ids[k]) for k in t)
                                                 for e, t in enumerate(tris)]
    text = "\n".join(lines) + "\n"
    (tmp_path / "panel.inp").write_text(text)
    source = np.array([[float(c) for c in ln.split(",")[1:4]] for ln in lines[3:3 + len(V)]])
    run = cli("run", str(PRESET), "--mesh", "panel.inp", "--out", "res", "--no-render", "--samples", "200",
              "--variants", "2", cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    bundle, shapes = expected_shapes(tmp_path / "res")
    assert np.array_equal(bundle.vertices, source)                    # float64, not Blender's float32
    assert np.max(np.abs(source.astype(np.float32) - source)) > 1e-5  # what a float32 image would lose
    out = cli("export", "res", "--format", "inp", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert (tmp_path / "res_inp" / "nominal.inp").read_bytes() == text.encode()
    for q in (1, 2):
        rows = (tmp_path / "res_inp" / f"variant_{q:04d}.inp").read_text().splitlines()[3:3 + len(V)]
        got = np.array([[float(c) for c in ln.split(",")[1:4]] for ln in rows])
        np.testing.assert_allclose(got, shapes[q], atol=1e-9, rtol=0)


@pytest.mark.main_blender_only
@pytest.mark.parametrize("fmt", ["obj", "ply", "stl"])
def test_a_mesh_file_at_car_body_coordinates_keeps_its_own_precision(tmp_path, fmt):
    """An OBJ, ASCII PLY or ASCII STL with 13-digit coordinates near 2000 mm: the study keeps the
    file's float64 numbers (not Blender's float32 image of them), and an OBJ export of the nominal
    writes them back as they read."""
    V, quads, tris = sheet()
    V = V + np.array([1999.0747383556, -812.3456789012, 1043.2109876543])
    F = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]], tris])
    text = {"obj": lambda: "".join(f"v {x!r} {y!r} {z!r}\n" for x, y, z in V.tolist())
                   + "".join(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F),
            "ply": lambda: (f"ply\nformat ascii 1.0\nelement vertex {len(V)}\nproperty double x\nproperty double y\n"
                            f"property double z\nelement face {len(F)}\nproperty list uchar int vertex_indices\n"
                            "end_header\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in V.tolist())
                            + "".join(f"3 {a} {b} {c}\n" for a, b, c in F)),
            "stl": lambda: "solid panel\n" + "".join(
                "facet normal 0 0 1\nouter loop\n" + "".join(f"vertex {x!r} {y!r} {z!r}\n" for x, y, z in V[t].tolist())
                + "endloop\nendfacet\n" for t in F) + "endsolid panel\n"}[fmt]()
    (tmp_path / f"panel.{fmt}").write_text(text)
    run = cli("run", str(PRESET), "--mesh", f"panel.{fmt}", "--out", "res", "--no-render", "--samples", "200",
              "--variants", "2", cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    bundle, shapes = expected_shapes(tmp_path / "res")
    # the importer may order the vertices its own way: compare as sets of rows
    assert sorted(map(tuple, bundle.vertices.tolist())) == sorted(map(tuple, V.tolist()))   # float64, exact
    assert np.max(np.abs(V.astype(np.float32) - V)) > 1e-5             # what a float32 image would lose
    out = cli("export", "res", "--format", "obj", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    rows = [ln.split()[1:] for ln in (tmp_path / "res_obj" / "nominal.obj").read_text().splitlines()
            if ln.startswith("v ")]
    assert sorted(tuple(map(float, r)) for r in rows) == sorted(map(tuple, V.tolist()))
    if fmt == "obj":                                                   # the very text of the source's lines
        assert [" ".join(r) for r in rows] == [ln[2:] for ln in text.splitlines() if ln.startswith("v ")]


def _read_binary_stl(path):
    data = path.read_bytes()
    n = struct.unpack("<I", data[80:84])[0]
    rec = np.frombuffer(data[84:], dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")], count=n)
    return rec["v"].astype(float)


@pytest.mark.main_blender_only
def test_meshes_and_csv_keep_the_study_order(tmp_path):
    run = cli("run", str(PRESET), "--out", "res", "--no-render", "--samples", "200", "--variants", "3",
              cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    bundle, shapes = expected_shapes(tmp_path / "res")
    F = np.asarray(bundle.faces)
    for fmt in ("stl", "ply", "obj", "csv"):
        out = cli("export", "res", "--format", fmt, "--variants", "2", "--out", f"x_{fmt}", cwd=tmp_path)
        assert out.returncode == 0, out.stderr
    tri = _read_binary_stl(tmp_path / "x_stl" / "variant_0002.stl")
    np.testing.assert_allclose(tri, shapes[2][F[:, :3]], atol=1e-4)              # float32 STL
    for fmt, op in (("ply", bpy.ops.wm.ply_import), ("obj", bpy.ops.wm.obj_import)):
        before = set(bpy.data.objects)
        op(filepath=str(tmp_path / f"x_{fmt}" / "variant_0002.{}".format(fmt)), forward_axis="Y", up_axis="Z")
        obj = next(o for o in bpy.data.objects if o not in before)
        co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
        obj.data.vertices.foreach_get("co", co)
        np.testing.assert_allclose(co.reshape(-1, 3), shapes[2], atol=1e-4)       # same vertex order
        assert len(obj.data.polygons) == len(F)
    table = np.loadtxt(tmp_path / "x_csv" / "variant_0002.csv", delimiter=",", skiprows=1)
    assert open(tmp_path / "x_csv" / "variant_0002.csv").readline().strip() == "vertex,x,y,z,dx,dy,dz,d"
    np.testing.assert_allclose(table[:, 1:4], shapes[2], atol=1e-8)
    np.testing.assert_allclose(table[:, 4:7], shapes[2] - bundle.vertices, atol=1e-8)
    d = np.einsum("vi,vi->v", bundle.normals, shapes[2] - bundle.vertices)       # nominal reference
    np.testing.assert_allclose(table[:, 7], d, atol=1e-8)


@pytest.mark.main_blender_only
def test_bad_exports_are_refused_and_write_nothing(tmp_path):
    run = cli("run", str(PRESET), "--out", "res", "--no-render", "--samples", "100", "--variants", "3",
              cwd=tmp_path)
    assert run.returncode == 0, run.stderr
    cases = [(["--format", "inp"], "was not made from a CAE deck"),
             (["--format", "stl", "--variants", "0-2"], "the study has variants 1-3"),
             (["--format", "stl", "--variants", "4"], "the study has variants 1-3"),
             (["--format", "stl", "--variants", "a-b"], "--variants must be numbers"),
             (["--format", "step"], "invalid choice")]
    for args, message in cases:
        res = cli("export", "res", *args, "--out", "bad", cwd=tmp_path)
        assert res.returncode == 2 and message in res.stderr and "Traceback" not in res.stderr, (args, res.stderr)
        assert not (tmp_path / "bad").exists()
    res = cli("export", "nowhere", "--format", "stl", cwd=tmp_path)
    assert res.returncode == 2 and "not a study folder" in res.stderr
    # A deck study whose deck was changed afterwards: refused, not silently mismatched.
    V, quads, tris = sheet(8)
    (tmp_path / "p.inp").write_text(abaqus_deck(V, quads, tris, np.arange(1, len(V) + 1), eol="\n"))
    assert cli("run", str(PRESET), "--mesh", "p.inp", "--out", "dk", "--no-render", "--samples", "100",
               "--variants", "2", cwd=tmp_path).returncode == 0
    deck = tmp_path / "dk" / "source_deck.inp"
    deck.write_text(deck.read_text().replace("export test panel", "edited"))
    res = cli("export", "dk", "--format", "inp", cwd=tmp_path)
    assert res.returncode == 2 and "not the deck this study was made from" in res.stderr
    res = cli("export", "dk", "--format", "bdf", "--deck", "p.inp", cwd=tmp_path)
    assert res.returncode == 2 and "export it as inp" in res.stderr
    assert cli("export", "dk", "--format", "inp", "--deck", "p.inp", cwd=tmp_path).returncode == 0


def _read_ply_vertices(path):
    data = path.read_bytes()
    head, body = data.split(b"end_header\n", 1)
    n = int(next(ln.split()[2] for ln in head.decode().splitlines() if ln.startswith("element vertex")))
    return np.frombuffer(body[: n * 24], "<f8").reshape(n, 3)


def test_file_export_writes_the_parts_variants(part, tmp_path):
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    assert bpy.ops.pse.export_variants(directory=str(tmp_path), format="ply", variants="1-2") == {"FINISHED"}
    folder = tmp_path / f"{part.name}_ply"
    assert sorted(p.name for p in folder.glob("*.ply")) == ["nominal.ply", "variant_0001.ply", "variant_0002.ply"]
    for q in (1, 2):
        np.testing.assert_allclose(_read_ply_vertices(folder / f"variant_{q:04d}.ply"), key_coordinates(part, f"PSE_{q:04d}"),
                                   atol=2e-4)
    # The same folder again needs the replace option; a deck export of a mesh part is refused.
    with pytest.raises(RuntimeError, match="holds an earlier result"):
        bpy.ops.pse.export_variants(directory=str(tmp_path), format="ply")
    assert bpy.ops.pse.export_variants(directory=str(tmp_path), format="ply", overwrite=True) == {"FINISHED"}
    with pytest.raises(RuntimeError, match="was not imported from a CAE deck"):
        bpy.ops.pse.export_variants(directory=str(tmp_path), format="inp")
    assert not (tmp_path / f"{part.name}_inp").exists()


def test_file_export_of_an_imported_deck(scene, tmp_path):
    V, quads, tris = sheet()
    ids = 500 + 2 * np.arange(len(V))
    text = abaqus_deck(V, quads, tris, ids)
    (tmp_path / "panel.inp").write_bytes(text.encode("latin-1"))
    assert bpy.ops.pse.import_cae(filepath=str(tmp_path / "panel.inp"), unit="mm") == {"FINISHED"}
    part = bpy.context.active_object
    part.pse.samples, part.pse.variants = 200, 3
    assert bpy.ops.pse.variants_generate() == {"FINISHED"}
    with pytest.raises(RuntimeError, match="export it as inp"):
        bpy.ops.pse.export_variants(directory=str(tmp_path), format="bdf")
    assert bpy.ops.pse.export_variants(directory=str(tmp_path), format="inp", variants="3") == {"FINISHED"}
    out = (tmp_path / "panel_inp" / "variant_0003.inp").read_bytes().decode("latin-1").splitlines(keepends=True)
    original = text.splitlines(keepends=True)
    assert [ln for i, ln in enumerate(out) if i not in node_lines(out, "abaqus")] == \
        [ln for i, ln in enumerate(original) if i not in node_lines(original, "abaqus")]
    got = {n.node_id: n.xyz for n in core.geometry.decks.scan_nodes("".join(out), "abaqus")}
    key = key_coordinates(part, "PSE_0003") * ext("pse_addon.units").mm_per_unit(scene)     # scene units -> mm (deck units)
    np.testing.assert_allclose([got[int(i)] for i in ids], key, atol=2e-4)
