"""Every real the product writes into a deck reads back as meant: through a 20-character cut (what
CalculiX reads of a number) and through CalculiX itself."""

import re
from types import SimpleNamespace

import numpy as np
import pytest

from core.assembly.decks import AssemblyMesh, deck_lines
from core.geometry import decks
from core.geometry.deck_numbers import CALCULIX_WIDTH, calculix_number, nastran_number, read_cut
from core.geometry.mesh import check_mesh
from core.reference import calculix as cx

#: Values that a plain repr() or a fixed precision writes wrongly for CalculiX.
HARD = [1.234567890123456e-05, -3.834879035340796e-13, 1234.5678901234567, -1876.1234567890124, 0.1 + 0.2, -0.0,
        1e-300, -1.2345678901234568e-300, 2.2250738585072014e-308, -123456789012.34567, 12.345678482055664,
        -0.0001234567890123456, 1.7976931348623157e308]


def close(a, b, rel=1e-12):
    return a == b or abs(a - b) <= rel * max(abs(a), abs(b))


@pytest.mark.parametrize("v", HARD)
def test_a_number_fits_twenty_characters_and_reads_back_cut_there(v):
    text = calculix_number(v)
    assert len(text) <= CALCULIX_WIDTH and close(read_cut(text), v), text
    if len(repr(v)) <= CALCULIX_WIDTH:
        assert float(text) == v                      # exact where the shortest exact text fits
    assert not re.search(r"e[-+]?$", text)            # never a cut exponent


def test_repr_of_the_hard_values_would_be_read_as_other_numbers():
    """What the check is for: the plain text of these is cut by CalculiX to another value."""
    assert read_cut(repr(1.234567890123456e-05)) == pytest.approx(1.234567890123456)
    assert len(repr(-3.834879035340796e-13)) > CALCULIX_WIDTH


def fields(lines):
    """Every comma-separated field of the deck's data lines that reads as a real (keywords aside)."""
    out = []
    for line in lines:
        if line.startswith("*"):
            continue
        for f in line.split(","):
            try:
                out.append((f.strip(), float(f)))
            except ValueError:
                pass
    return out


def assert_deck_reads_back(lines):
    found = fields(lines)
    assert found
    for text, value in found:
        assert len(text) <= CALCULIX_WIDTH and close(read_cut(text), value), text


def hard_part():
    """A square of 2 x 2 quads at car-body coordinates, its corners off by the hard small values."""
    base = np.array([1234.5678901234567, -876.1234567890124, 1543.2109876543211])
    g = np.array([[i, j, 0.0] for i in range(3) for j in range(3)], dtype=float) * 10.0
    V = base + g
    V[0] += [1.234567890123456e-05, -3.834879035340796e-13, 0.1 + 0.2]
    F = np.array([[0, 3, 4, 1], [1, 4, 5, 2], [3, 6, 7, 4], [4, 7, 8, 5]])
    return V, F


def tilted_normal():
    n = np.array([1.234567890123456e-05, -3.834879035340796e-13, 1.0])
    return (n / np.linalg.norm(n)).tolist()


def test_the_restrained_deck_reads_back(tmp_path):
    V, F = hard_part()
    N = check_mesh(V, F).normals
    specs = [{"point": V[k].tolist(), "direction": d} for k, d in ((0, "x"), (0, "y"), (2, "z"), (6, "z"),
                                                                   (8, tilted_normal()), (6, "y"))]
    fixture = cx.resolve_fixture(specs, V, N, {})
    path = cx.write_deck(tmp_path / "f.inp", V, F, cx.Material(1.95, 210000.0, 0.3), fixture,
                         np.array([HARD[:6], HARD[6:12]]))
    lines = path.read_text().splitlines()
    assert_deck_reads_back(lines)
    nodes = [ln for ln in lines[lines.index("*NODE") + 1:] if not ln.startswith("*")][:len(V)]
    written = np.array([[float(f) for f in ln.split(",")[1:]] for ln in nodes])
    assert np.all(np.abs(written - V) <= 1e-12 * np.abs(V) + 1e-300)     # the coordinates as they are


def test_the_assembly_decks_read_back():
    V, F = hard_part()
    part = SimpleNamespace(vertices=V, faces=F, material=cx.Material(0.7, 69000.123456789012, 0.33))
    dofs = [{"name": f"D{i}", "part": "a", "kind": "locator" if i < 6 else "clamp", "vertex": v, "point": V[v],
             "direction": np.asarray(d), "dof": ax, "offset": 0}
            for i, (v, d, ax) in enumerate([(0, [1, 0, 0], 0), (0, [0, 1, 0], 1), (2, [0, 0, 1], 2), (6, [0, 0, 1], 2),
                                            (6, [0, 1, 0], 1), (8, tilted_normal(), 2), (4, tilted_normal(), 2)])]
    mesh = AssemblyMesh(["a"], [part], dofs, [])
    for joined in (False, True):
        assert_deck_reads_back(deck_lines(mesh, joined, "read-back"))


def test_an_exported_abaqus_variant_reads_back_through_the_cut():
    V, F = hard_part()
    text = "*NODE\n" + "".join(f"{i + 1}, 0.0, 0.0, 0.0\n" for i in range(len(V)))
    out = decks.replace_nodes(text, "abaqus", {i + 1: V[i] for i in range(len(V))})
    for line in out.splitlines()[1:]:
        xyz = [read_cut(f) for f in line.split(",")[1:]]
        assert np.allclose(xyz, V[int(line.split(",")[0]) - 1], rtol=1e-12, atol=0)
        assert all(len(f.strip()) <= CALCULIX_WIDTH for f in line.split(","))


def test_nastran_fields_keep_their_widths():
    for v in HARD[:-1]:
        for width in (8, 16):
            text = nastran_number(v, width)
            assert len(text) <= width
            assert close(float(text), v, rel=10 ** -(width - 7)) or abs(v) < 1e-99
        assert float(nastran_number(v)) == v                   # free field as given: exact


def test_calculix_itself_reads_an_exported_deck_as_written(tmp_path, ccx):
    """The .frd echoes the nodes as CalculiX read them (six significant digits)."""
    _, F = hard_part()
    V = np.array([[i, j, 0.0] for i in range(3) for j in range(3)], dtype=float) * 10.0
    V[0] = [1.234567890123456e-05, -1.2345678901234567e-05, 3.834879035340796e-13]   # near 0: the tiny part shows
    lines = ["*NODE"] + [f"{i + 1}, 0, 0, 0" for i in range(len(V))]
    lines += ["*ELEMENT, TYPE=S4, ELSET=P"] + [f"{e + 1}, " + ", ".join(str(n + 1) for n in q) for e, q in enumerate(F)]
    lines += ["*MATERIAL, NAME=M", "*ELASTIC", "210000., 0.3", "*SHELL SECTION, ELSET=P, MATERIAL=M", "1.",
              "*BOUNDARY", "5, 1, 6, 0", "*STEP", "*STATIC", "*NODE FILE, OUTPUT=2D", "U", "*END STEP"]
    deck = decks.replace_nodes("\n".join(lines) + "\n", "abaqus", {i + 1: V[i] for i in range(len(V))})
    (tmp_path / "v.inp").write_text(deck)
    cx.run_job(ccx, tmp_path, "v")
    read = {}
    block = False
    for line in (tmp_path / "v.frd").read_text().splitlines():
        if line.startswith("    2C"):
            block = True
        elif block and line.startswith(" -1"):
            read[int(line[3:13])] = [float(line[13 + 12 * k:25 + 12 * k]) for k in range(3)]
        elif block and line.startswith(" -3"):
            break
    np.testing.assert_allclose(read[1], V[0], rtol=1e-5)
    for i in range(1, len(V)):
        np.testing.assert_allclose(read[i + 1], V[i], rtol=1e-5, atol=1e-9)
