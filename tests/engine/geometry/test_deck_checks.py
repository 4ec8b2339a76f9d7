"""A deck's cards checked before meshio reads it: every problem names the deck's node or element ID
and its line; what a study of the shells leaves out is said."""

import pytest

from core.geometry import deck_checks, mesh_files

NODES = ["*NODE", "1, 0.0, 0.0, 0.0", "2, 10.0, 0.0, 0.0", "3, 10.0, 10.0, 0.0", "4, 0.0, 10.0, 0.0"]
QUAD = ["*ELEMENT, TYPE=S4R, ELSET=P", "11, 1, 2, 3, 4"]
GRIDS = ["BEGIN BULK", "GRID    1               0.0     0.0     0.0", "GRID    2               10.0    0.0     0.0",
         "GRID    3               10.0    10.0    0.0", "GRID    4               0.0     10.0    0.0"]
CQUAD = ["CQUAD4  11      1       1       2       3       4"]


def abaqus(**replace):
    lines = NODES + QUAD
    for k, v in replace.items():
        lines[int(k[1:])] = v
    return lines


@pytest.mark.parametrize("suffix,lines,message", [
    (".inp", abaqus(n2="2, 10.0, 0.0"), "node 2 on line 3 gives 2 of its 3 coordinates"),
    (".inp", abaqus(n2="2, 10.0, , 0.0"), "node 2 on line 3 gives 2 of its 3 coordinates"),
    (".inp", abaqus(n2="2, 10.0, abc, 0.0"), "node 2 on line 3: the coordinate 'abc' is not a number"),
    (".inp", abaqus(n2="x2, 10.0, 0.0, 0.0"), "line 3: the node ID 'x2' is not a number"),
    (".inp", abaqus(n2="1, 10.0, 0.0, 0.0"), "node 1 is defined twice, on line 2 and line 3"),
    (".inp", abaqus(n6="11, 1, 2, 3"), r"element 11 \(S4R\) on line 7 lists 3 of its 4 nodes"),
    (".inp", abaqus(n6="11, 1, 2, a, 4"), "element 11 on line 7: the node 'a' is not a number"),
    (".inp", abaqus(n6="11, 1, 2, 3, 9"), "element 11 on line 7 uses node 9, which the deck does not define"),
    (".bdf", GRIDS[:1] + ["GRID    1               0.0     0.0"] + GRIDS[2:] + CQUAD,
     "node 1 on line 2 gives 2 of its 3 coordinates"),
    (".bdf", GRIDS[:1] + ["GRID,1,,0.0,0.0"] + GRIDS[2:] + CQUAD, "node 1 on line 2 gives 2 of its 3 coordinates"),
    (".bdf", GRIDS[:1] + ["GRID    1               0.0     abc     0.0"] + GRIDS[2:] + CQUAD,
     "node 1 on line 2: the coordinate 'abc' is not a number"),
    (".bdf", GRIDS + ["CQUAD4  11      1       1       2       3       9"],
     "element 11 on line 6 uses node 9, which the deck does not define"),
    (".nas", GRIDS + ["CTRIA3,12,1,1,2"], r"element 12 \(CTRIA3\) on line 6 lists 2 of its 3 nodes"),
])
def test_every_bad_card_is_named_by_its_id_and_line(tmp_path, suffix, lines, message):
    path = tmp_path / f"deck{suffix}"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=f"deck{suffix}: {message}"):
        deck_checks.check_deck(path)


def test_good_cards_pass_and_what_the_study_leaves_out_is_said(tmp_path):
    path = tmp_path / "mixed.inp"
    s8r = ["*NODE"] + [f"{i}, {x}, {y}, 0.0" for i, (x, y) in enumerate(
        [(0, 0), (5, 0), (10, 0), (10, 5), (10, 10), (5, 10), (0, 10), (0, 5)], start=1)]
    s8r += ["*ELEMENT, TYPE=S8R, ELSET=P", "1, 1, 3, 5, 7,", "2, 4, 6, 8", "*ELEMENT, TYPE=B31, ELSET=B", "2, 1, 3",
            "3, 3, 5", "*ELEMENT OUTPUT", "S"]
    path.write_text("\n".join(s8r) + "\n")
    cards = deck_checks.check_deck(path)
    assert len(cards.nodes) == 8 and cards.shells == [(1, 11, [1, 3, 5, 7, 2, 4, 6, 8])]
    notes = cards.notes()
    assert notes[0] == "left out elements that are not shells: 2 B31 (the study is of the shells)"
    assert "second-order shells (1 S8R): the study uses their corner nodes" in notes[1]
    bdf = tmp_path / "beams.bdf"
    bdf.write_text("\n".join(GRIDS + CQUAD + ["CBAR,20,2,1,2,0.,0.,1.", "CBEAM   21      2       2       3"]) + "\n")
    assert deck_checks.check_deck(bdf).notes() == ["left out elements that are not shells: 1 CBAR, 1 CBEAM (the "
                                                   "study is of the shells)"]


def test_obj_faces_beyond_its_vertices_are_noted(tmp_path):
    path = tmp_path / "part.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 2 7\nf 1/1 0 3\nf -1 -2 -3\n")
    assert mesh_files.face_notes(path) == ["2 faces refer to vertices the file does not have (the first on line 5): "
                                           "Blender's importer leaves them out"]
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    assert mesh_files.face_notes(path) == []


def test_cards_read_in_bulk_equal_cards_read_one_by_one(tmp_path, monkeypatch):
    n = 30
    lines = ["*NODE"] + [f"{1000 + i * n + j}, {0.5 * i:.4f}, {0.5 * j:.4f}, {0.01 * i * j:.6f}"
                         for i in range(n) for j in range(n)]
    lines += ["*ELEMENT, TYPE=S4R, ELSET=P"] + [
        f"{7 + i * n + j}, {1000 + i * n + j}, {1000 + (i + 1) * n + j}, {1000 + (i + 1) * n + j + 1}, "
        f"{1000 + i * n + j + 1}" for i in range(n - 1) for j in range(n - 1)]
    path = tmp_path / "grid.inp"
    path.write_text("\n".join(lines) + "\n")
    bulk = deck_checks.check_deck(path)
    assert len(bulk.blocks) == 1 and not bulk.single                   # the fast path was taken
    monkeypatch.setattr(deck_checks.DeckCards, "node_block", lambda self, rows: False)
    monkeypatch.setattr(deck_checks.DeckCards, "shell_block", lambda self, kind, rows, count: False)
    path.write_text("\n".join(lines) + "\n** read again\n")          # other contents: not the scan kept
    single = deck_checks.check_deck(path)
    assert not single.blocks and single.nodes == bulk.nodes and single.shells == bulk.shells
    assert single.shell_types == bulk.shell_types == {"S4R": (n - 1) ** 2}


def test_numbers_calculix_would_cut_are_named_with_what_it_would_read(tmp_path):
    """A node written with repr() (21 characters): read here in full, and the note says what
    CalculiX makes of it (the exponent cut away: 1.23, not 1.23e-05)."""
    path = tmp_path / "long.inp"
    path.write_text("\n".join(abaqus(n3="3, 10.0, 1.234567890123456e-05, 0.0",
                                     n4="4, -3.834879035340796e-13, 10.0, 0.0")) + "\n")
    notes = deck_checks.check_deck(path).notes()
    assert len(notes) == 1
    assert notes[0].startswith("warning: 2 node cards of long.inp hold numbers longer than 20 characters, the first "
                               "node 3 on line 4 (1.234567890123456e-05)")
    assert "would take this one as 1.234567890123456;" in notes[0] and "keeps your lines as they are" in notes[0]
    path.write_text("\n".join(abaqus()) + "\n")
    assert deck_checks.check_deck(path).notes() == []
