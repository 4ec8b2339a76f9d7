"""A failed CalculiX run shows its deck: the message gives CalculiX's first *ERROR line, the deck line
it names and the part behind the model's numbers, and the decks and messages are kept in a folder
beside --out, which stays as it was. CalculiX itself fails here (a deck card it cannot read), or a
stand-in that answers as CalculiX does where a real failure cannot be made on purpose."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from core.assembly.decks import AssemblyMesh, deck_lines
from core.assembly.influence import mesh_locator
from core.reference import calculix as cx
from core.reference.ccx_failures import failure_folder

ROOT = Path(__file__).resolve().parents[3]
ASSEMBLY = ROOT / "presets" / "hinge_on_panel.toml"

#: Run the real ccx, after writing into the joined deck's first equation a coefficient of 22
#: characters (CalculiX reads 20: "*ERROR reading *EQUATION").
SPOIL_JOINED = """\
    if [ "$2" = joined ]; then
      {python} - "$2.inp" <<'EOF'
    import sys
    lines = open(sys.argv[1]).read().split("\\n")
    at = lines.index("*EQUATION") + 2
    fields = lines[at].split(",")
    fields[2] = " -3.834879035340796e-13"
    lines[at] = ",".join(fields)
    open(sys.argv[1], "w").write("\\n".join(lines))
    EOF
    fi
    exec {ccx} "$@"
"""


def wrapper(tmp_path, body, ccx):
    path = tmp_path / "ccx_wrapper"
    path.write_text("#!/bin/sh\n" + textwrap.dedent(body).format(python=sys.executable, ccx=ccx))
    path.chmod(0o755)
    return path


def engine(*args, cwd, env):
    return subprocess.run([sys.executable, "-m", "core", *map(str, args)], cwd=cwd, capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **env}, timeout=300)


def test_a_deck_calculix_cannot_read_is_kept_beside_out_and_its_card_named(tmp_path, ccx):
    env = {"PSE_CCX": str(wrapper(tmp_path, SPOIL_JOINED, ccx))}
    proc = engine("run", ASSEMBLY, "--out", "res", "--samples", "50", cwd=tmp_path, env=env)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert "CalculiX failed (exit code 201): *ERROR reading *EQUATION" in proc.stderr
    kept = tmp_path / "res.ccx-failed-1"
    joined = (kept / "joined.inp").read_text().splitlines()
    line = next(i for i, text in enumerate(joined) if "-3.834879035340796e-13" in text)
    assert f"the card is line {line + 1} of joined.inp: {joined[line].strip()}" in proc.stderr
    assert f"kept in {kept}" in proc.stderr and not (tmp_path / "res").exists()
    assert {"apart.inp", "joined.inp", "joined.log", "README.md"} <= {p.name for p in kept.iterdir()}
    readme = (kept / "README.md").read_text()
    assert "`joined.inp`: the joined assembly on its locators" in readme and "*ERROR reading *EQUATION" in readme
    again = engine("run", ASSEMBLY, "--out", "res", "--samples", "50", cwd=tmp_path, env=env)
    assert again.returncode == 2 and (tmp_path / "res.ccx-failed-2" / "joined.inp").is_file()
    assert len(joined) == len((tmp_path / "res.ccx-failed-2" / "joined.inp").read_text().splitlines())


def test_a_model_element_calculix_names_is_told_as_the_part_face_behind_it(tmp_path, ccx):
    body = """\
        if [ "$2" = joined ]; then
          echo " *ERROR in e_c3d: nonpositive jacobian determinant in element 3000" > $2.log
          echo " *ERROR in e_c3d: nonpositive jacobian determinant in element 3000"
          exit 201
        fi
        exec {ccx} "$@"
    """
    proc = engine("run", ASSEMBLY, "--out", "res", "--samples", "50", cwd=tmp_path,
                  env={"PSE_CCX": str(wrapper(tmp_path, body, ccx))})
    assert proc.returncode == 2, proc.stderr
    # The plate's 2145 vertices come first: 4000-odd triangles, so element 3000 is one of its faces.
    assert "element 3000 of the model is face 2999 of part 'plate'" in proc.stderr


def test_the_locators_name_vertices_handles_and_faces_by_the_users_numbers():
    quads = np.array([[0, 1, 2, 3]])
    tris = np.array([[0, 1, 2], [0, 2, 3]])
    X = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]])
    a = SimpleNamespace(vertices=X, faces=quads, material=cx.Material(), node_ids=np.array([101, 102, 103, 104]))
    b = SimpleNamespace(vertices=X + [0, 0, -1], faces=tris, material=cx.Material(), element_ids=np.array([71, 72]))
    dofs = [{"name": "N1", "part": "b", "kind": "locator", "vertex": 2, "point": X[2], "direction": np.eye(3)[2],
             "dof": 2, "offset": 4}]
    mesh = AssemblyMesh(["a", "b"], [a, b], dofs, [])
    locate = mesh_locator(mesh)
    assert locate("node", 3) == "vertex 2 of part 'a' (its node 103)"
    assert locate("node", 6) == "vertex 1 of part 'b'"
    assert locate("node", 9) == "the handle of locator 'N1' on part 'b'"
    assert locate("element", 3) == "face 1 of part 'b' (its element 72)" and locate("element", 4) is None
    lines, numbered, inside = deck_lines(mesh, False, "x"), [], False
    for ln in lines:
        inside = ln.startswith("*ELEMENT") or (inside and not ln.startswith("*"))
        if inside and not ln.startswith("*"):
            numbered.append([int(v) for v in ln.split(",")])
    assert [e[0] for e in numbered] == [1, 2, 3] and numbered[2][1:] == [5, 7, 8]     # b's second face, offset 4
    fixture = cx.resolve_fixture([{"point": [1, 1, 0], "direction": [1.0, 1.0, 0.0]}] +
                                 [{"point": p, "direction": d} for p, d in (([0, 0, 0], "x"), ([0, 0, 0], "y"),
                                                                            ([0, 0, 0], "z"), ([1, 0, 0], "z"),
                                                                            ([0, 1, 0], "z"), ([1, 0, 0], "y"))],
                                 X, np.tile([0.0, 0, 1], (4, 1)), {})
    own = cx.part_locator(4, tris, fixture, node_ids=[7, 8, 9, 10], element_ids=[501, 502])
    assert own("node", 2) == "vertex 1 of the part (your node 8)"
    assert own("element", 2) == "face 1 of the part (your element 502)"
    assert own("node", 5) == f"the extra node of fixture point '{fixture[0]['name']}'"


def test_a_failure_folder_is_new_each_time_and_beside_the_output(tmp_path):
    first, second = failure_folder(tmp_path / "out"), failure_folder(tmp_path / "out")
    assert (first.name, second.name) == ("out.ccx-failed-1", "out.ccx-failed-2")
    assert first.parent == tmp_path and not (tmp_path / "out").exists()
