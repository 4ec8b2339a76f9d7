"""A Nastran deck's properties: each PID's shells a vertex group, its PSHELL / MAT1 the section of an
FE model, and the Nastran twin of an Abaqus part solved as that part (never as 1 mm steel)."""

import sys

import numpy as np
from addon_helpers import ROOT, ext

core = ext("core")
cae = ext("pse_addon.jobs.cae")
sys.path.insert(0, str(ROOT / "tests" / "engine" / "reference"))
from test_sections import fixture_of, two_thickness_deck  # noqa: E402  (the engine's own two-thickness strip)


def nastran_twin(abaqus, path):
    """The same strip as free-field Nastran: GRID, CQUAD4 with PID 3 (web) or 7 (flange), PSHELL, MAT1."""
    lines, pid, out = abaqus.read_text().splitlines(), None, ["BEGIN BULK"]
    for ln in lines:
        if ln.startswith("*ELEMENT"):
            pid = 3 if "WEB" in ln else 7
        elif ln.startswith("*"):
            pid = "node" if ln == "*NODE" else None
        elif pid == "node":
            n, x, y, z = (f.strip() for f in ln.split(","))
            out.append(f"GRID,{n},,{x},{y},{z}")
        elif pid in (3, 7):
            e, *nodes = (f.strip() for f in ln.split(","))
            out.append(f"CQUAD4,{e},{pid}," + ",".join(nodes))
    out += ["PSHELL,3,1,1.95", "PSHELL,7,1,0.8", "MAT1,1,210000.,,0.3", "ENDDATA"]
    path.write_text("\n".join(out) + "\n")


def solved(path):
    part = cae.read_deck_part(path)
    material = core.study.preparation.study_material(core.StudyConfig(), cae.deck_material(path))
    return part, material


def test_a_nastran_twin_has_its_properties_as_groups_and_sections_and_solves_as_the_abaqus_part(tmp_path):
    ids = two_thickness_deck(tmp_path / "strip.inp")
    nastran_twin(tmp_path / "strip.inp", tmp_path / "strip.bdf")
    a, ma = solved(tmp_path / "strip.inp")
    n, mn = solved(tmp_path / "strip.bdf")
    assert sorted(n.groups) == ["PID 3", "PID 7"] and n.groups["PID 3"].sum() == a.groups["WEB"].sum()
    assert [(s.name, s.thickness, len(s.faces)) for s in mn.sections] == [("PID 3", 1.95, 150), ("PID 7", 0.8, 150)]
    np.testing.assert_array_equal(n.node_ids, a.node_ids)
    F = [np.vstack(p.faces) for p in (a, n)]
    S = [core.reference.calculix.influence_coefficients(p.vertices, f, m, fixture_of(p.vertices, ids, p.node_ids))[0]
         for p, f, m in zip((a, n), F, (ma, mn))]
    assert np.abs(S[0]).max() > 0.5 and np.abs(S[0] - S[1]).max() < 1e-5 * np.abs(S[0]).max()
