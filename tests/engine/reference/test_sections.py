"""A deck's sections in every FE model: a part of two thicknesses is solved with them, and its
influence fields agree with CalculiX running the user's own deck; the preset's material overrides
them and says so; a deck without a readable section is refused, never taken as 1 mm steel."""

import numpy as np
import pytest

from core.geometry import abaqus_deck
from core.reference import calculix as cx
from core.study.config import StudyConfig
from core.study.preparation import study_material


def two_thickness_deck(path, t_web=1.95, t_flange=0.8):
    """A 60 x 20 mm strip of 2 mm quads at car-body coordinates: x < 30 mm in set WEB, the rest FLANGE."""
    nx, ny, step = 31, 11, 2.0
    base = np.array([1834.567890123, -712.2345678901, 1043.765432109])
    ids = 5001 + np.arange(nx * ny).reshape(nx, ny)
    xyz = {int(ids[i, j]): base + [i * step, j * step, 0.0] for i in range(nx) for j in range(ny)}
    lines = ["*NODE"] + [f"{n}, {x!r}, {y!r}, {z!r}" for n, (x, y, z) in xyz.items()]
    web, flange = [], []
    for i in range(nx - 1):
        for j in range(ny - 1):
            card = f"{i * 100 + j + 1}, {ids[i, j]}, {ids[i + 1, j]}, {ids[i + 1, j + 1]}, {ids[i, j + 1]}"
            (web if i < 15 else flange).append(card)
    lines += ["*ELEMENT, TYPE=S4, ELSET=WEB"] + web + ["*ELEMENT, TYPE=S4, ELSET=FLANGE"] + flange
    lines += ["*SHELL SECTION, ELSET=WEB, MATERIAL=STEEL", f"{t_web}", "*SHELL SECTION, ELSET=FLANGE, MATERIAL=STEEL",
              f"{t_flange}", "*MATERIAL, NAME=STEEL", "*ELASTIC", "210000.0, 0.3"]
    path.write_text("\n".join(lines) + "\n")
    return ids


def part_of(path, config=None):
    cards = abaqus_deck.scan(path)
    V, faces, node_ids, groups, element_ids = abaqus_deck.shell_mesh(cards)
    F = np.vstack(faces)
    material = study_material(config or StudyConfig(), abaqus_deck.deck_sections(cards, element_ids))
    return V, F, node_ids, material


def fixture_of(V, ids, node_ids):
    """Clamped at the short edge (x, y, z at the first two rows of nodes: one row alone is a hinge for
    shells), the far corner pushed along z."""
    index = {int(n): k for k, n in enumerate(node_ids)}
    specs = [{"point": V[index[int(n)]].tolist(), "direction": d} for n in ids[:2].ravel() for d in "xyz"]
    specs += [{"point": V[index[int(ids[-1, -1])]].tolist(), "direction": "z"}]
    return cx.resolve_fixture(specs, V, np.tile([0.0, 0.0, 1.0], (len(V), 1)), {})


def direct_on_the_users_deck(tmp_path, deck, ids, fixture, node_ids, ccx):
    """CalculiX on the user's deck itself with the fixture's last DOF moved 1 mm, the others held."""
    lines = [deck.read_text(), "*BOUNDARY"]
    for k, f in enumerate(fixture):
        axis = int(np.argmax(np.abs(f["direction"]))) + 1
        lines.append(f"{int(node_ids[f['vertex']])}, {axis}, {axis}, {1.0 if k == len(fixture) - 1 else 0.0}")
    lines += ["*STEP", "*STATIC", "*NODE FILE, OUTPUT=2D", "U", "*END STEP"]
    (tmp_path / "own.inp").write_text("\n".join(lines) + "\n")
    cx.run_job(ccx, tmp_path, "own")
    U = cx.read_frd(tmp_path / "own.frd", int(node_ids.max()))[0]
    return U[node_ids - 1]


def test_a_two_thickness_deck_is_solved_with_both_and_agrees_with_calculix_on_the_deck_itself(tmp_path, ccx):
    deck = tmp_path / "strip.inp"
    ids = two_thickness_deck(deck)
    V, F, node_ids, material = part_of(deck)
    assert [(s.name, s.thickness, len(s.faces)) for s in material.sections] == [("WEB", 1.95, 150), ("FLANGE", 0.8, 150)]
    fixture = fixture_of(V, ids, node_ids)
    S, _ = cx.influence_coefficients(V, F, material, fixture, ccx=ccx)
    ours = S[-1]
    direct = direct_on_the_users_deck(tmp_path, deck, ids, fixture, node_ids, ccx)
    scale = np.abs(direct).max()
    assert scale > 0.5 and np.abs(ours - direct).max() < 1e-4 * scale
    one = cx.influence_coefficients(V, F, cx.Material(1.95, 210000.0, 0.3), fixture, ccx=ccx)[0][-1]
    assert np.abs(one - ours).max() > 1e-2 * scale               # the thinner flange shows


def test_the_presets_material_overrides_the_sections_and_says_so(tmp_path):
    deck = tmp_path / "strip.inp"
    two_thickness_deck(deck)
    cards = abaqus_deck.scan(deck)
    sections = abaqus_deck.deck_sections(cards, abaqus_deck.shell_mesh(cards)[4])
    notes = []
    m = study_material(StudyConfig.from_dict({"material": {"thickness": 1.2}}), sections, notes)
    assert (m.thickness, m.sections) == (1.2, []) and "overrides the deck's sections (WEB 1.95 mm, FLANGE 0.8 mm)" in notes[0]


def test_a_deck_without_a_readable_section_is_refused_not_taken_as_steel(tmp_path):
    deck = tmp_path / "strip.inp"
    two_thickness_deck(deck)
    text = deck.read_text()
    deck.write_text(text.replace("*SHELL SECTION, ELSET=FLANGE, MATERIAL=STEEL\n0.8\n", ""))
    cards = abaqus_deck.scan(deck)
    some = abaqus_deck.deck_sections(cards, abaqus_deck.shell_mesh(cards)[4])
    with pytest.raises(ValueError, match=r"150 shells of the deck have no section .* \(the first is element 1501\)"):
        study_material(StudyConfig(), some)
    deck.write_text(text.split("*SHELL SECTION")[0])
    cards = abaqus_deck.scan(deck)
    with pytest.raises(ValueError, match="no readable section"):
        study_material(StudyConfig(), abaqus_deck.deck_sections(cards, abaqus_deck.shell_mesh(cards)[4]))


def test_sections_that_no_longer_fit_the_parts_faces_are_refused_naming_it():
    from core.reference.sections import Material, Section, material_lines
    m = Material(sections=[Section("WEB", np.array([0, 5]), 1.0, 210000.0, 0.3),
                           Section("FLANGE", np.array([1]), 2.0, 210000.0, 0.3)])
    assert "*ELSET, ELSET=P_S1" in material_lines(m, "P", "M", np.arange(1, 7))
    with pytest.raises(ValueError, match="the part has 3 faces, but its deck's sections name face 5"):
        material_lines(m, "P", "M", np.arange(1, 4))
