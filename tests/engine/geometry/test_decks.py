"""Decks as text (core.geometry.decks): node cards found in every Abaqus / Nastran form, coordinates replaced
to 1e-6 mm, every other byte kept."""

import numpy as np
import pytest

from core.geometry import decks
from core.study.export import parse_variants, write_obj, write_ply

ABAQUS = ("*HEADING\r\nx\r\n** *NODE in a comment\r\n*Node, nset=N\r\n  7,1.0,2.0,3.0\r\n8, 4., 5., 6.\r\n"
          "*NODE OUTPUT\r\nU\r\n*ELEMENT, TYPE=S3\r\n1, 7, 8, 7\r\n")
NASTRAN = ("$ c\nBEGIN BULK\n"
           "GRID    1       5       1.5-3   -2.+2   .5      7\n"
           "GRID,2,,1.0,2.0,3.0,,,$ tail\n"
           "GRID*   3                               1.25            2.5\n"
           "*       3.75            0\n"
           "ENDDATA\n")


@pytest.mark.parametrize("text,expected", [("1.5-3", 1.5e-3), ("-2.+2", -200.0), (".5", 0.5), ("1.5D-3", 1.5e-3),
                                           ("  ", 0.0), ("3", 3.0), ("1.e5", 1e5), ("-7.25E+01", -72.5)])
def test_nastran_reals(text, expected):
    assert decks.nastran_float(text) == pytest.approx(expected, rel=1e-15)


def test_nodes_are_found_in_every_form():
    a = decks.scan_nodes(ABAQUS, "abaqus")
    assert [(n.node_id, n.xyz) for n in a] == [(7, (1.0, 2.0, 3.0)), (8, (4.0, 5.0, 6.0))]
    n = decks.scan_nodes(NASTRAN, "nastran")
    assert [x.node_id for x in n] == [1, 2, 3] and [x.style for x in n] == ["small", "free", "large"]
    assert n[0].xyz == pytest.approx((1.5e-3, -200.0, 0.5)) and n[2].xyz == (1.25, 2.5, 3.75)
    with pytest.raises(ValueError, match="INPUT="):
        decks.scan_nodes("*NODE, INPUT=nodes.inp\n", "abaqus")
    with pytest.raises(ValueError, match="line 2"):
        decks.scan_nodes("*NODE\nabc, 1, 2, 3\n", "abaqus")


def test_replacing_keeps_every_other_byte_and_reads_back_to_1e_6():
    new = {7: (123.4567891234, -0.000001, 1e4 + 1e-6), 8: (0.0, 0.0, 0.0)}
    out = decks.replace_nodes(ABAQUS, "abaqus", new)
    assert out.count("\r\n") == ABAQUS.count("\r\n")
    keep = lambda t: [ln for ln in t.splitlines(True) if not ln.lstrip()[:1].isdigit() or ln.startswith("1,")]  # noqa: E731
    assert keep(out) == keep(ABAQUS)
    got = {n.node_id: n.xyz for n in decks.scan_nodes(out, "abaqus")}
    for k, v in new.items():
        np.testing.assert_allclose(got[k], v, atol=1e-7, rtol=0)
    moved = {1: (1.000000123, 2.0, -3.5), 2: (7.0, 8.0, 9.000000123), 3: (-1.0, 0.5, 100.000000456)}
    out = decks.replace_nodes(NASTRAN, "nastran", moved)
    lines = out.splitlines()
    assert lines[:2] == ["$ c", "BEGIN BULK"] and lines[-1] == "ENDDATA"
    assert lines[2].startswith("GRID*   1") and lines[2][24:40].strip() == "5"      # CP 5 kept, large field
    assert lines[3].startswith("*") and lines[3][24:40].strip() == "7"              # CD kept
    assert lines[4].endswith("$ tail") and lines[4].startswith("GRID,2,,")
    nodes = decks.scan_nodes(out, "nastran")
    got = {n.node_id: n.xyz for n in nodes}
    for k, v in moved.items():
        np.testing.assert_allclose(got[k], v, atol=1e-7, rtol=0)
    assert [n.style for n in nodes] == ["large", "free", "large"]
    assert all(len(ln) <= 80 for ln in lines)


def test_small_field_cp_is_kept():
    out = decks.replace_nodes(NASTRAN, "nastran", {1: (0.0, 0.0, 0.0)})
    first = out.splitlines()[2]
    assert first[8:24].strip() == "1" and first[24:40].strip() == "5"                 # ID, CP


def test_variant_lists():
    assert parse_variants("1-3,5", 6) == [1, 2, 3, 5]
    assert parse_variants(None, 3) == [1, 2, 3] and parse_variants("all", 2) == [1, 2]
    for bad in ("0", "7", "2-9", "x", ""):
        with pytest.raises(ValueError):
            parse_variants(bad, 6)


def test_ply_and_obj_keep_mixed_polygons_in_order(tmp_path):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0.5]], dtype=float)
    F = np.array([[0, 1, 2, 3], [1, 4, 2, -1], [0, 1, 3, -1]])
    write_ply(tmp_path / "m.ply", V, F)
    data = (tmp_path / "m.ply").read_bytes()
    body = data[data.index(b"end_header\n") + len(b"end_header\n"):]
    np.testing.assert_array_equal(np.frombuffer(body[:V.size * 8], "<f8").reshape(-1, 3), V)
    rest = body[V.size * 8:]
    assert rest[0] == 4 and list(np.frombuffer(rest[1:17], "<i4")) == [0, 1, 2, 3]
    assert rest[17] == 3 and list(np.frombuffer(rest[18:30], "<i4")) == [1, 4, 2]
    write_obj(tmp_path / "m.obj", V, F)
    faces = [ln.split()[1:] for ln in (tmp_path / "m.obj").read_text().splitlines() if ln.startswith("f ")]
    assert faces == [["1", "2", "3", "4"], ["2", "5", "3"], ["1", "2", "4"]]
