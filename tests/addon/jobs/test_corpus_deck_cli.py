"""The corpus deck (HyperMesh-style headers and comments, an *INCLUDE, S4R and S3 shells in two sets
of two thicknesses, an S8R patch, beams) through the command line: `run`, `export` of a variant as a
deck that stands on its own, and `fit` of that exported deck back to the study (captured)."""

import json
import sys

import numpy as np
import pytest
from addon_helpers import ROOT, ext
from cli_runner import run_cli as cli

core = ext("core")
sys.path.insert(0, str(ROOT / "tests" / "engine" / "geometry"))
from test_abaqus_deck import write_corpus  # noqa: E402  (the engine's own corpus deck)

pytestmark = pytest.mark.main_blender_only


def test_the_corpus_deck_runs_exports_a_self_contained_deck_and_fits_it_back(tmp_path):
    write_corpus(tmp_path)
    (tmp_path / "p.toml").write_text('[envelope]\ncounts = [3, 2, 2]\n[tolerance]\nlimit = 1.0\n'
                                     'regions = [{ group = "flange", limit = 0.5 }]\n'
                                     "[sampling]\nsamples = 200\nvariants = 2\n")
    out = cli("run", "p.toml", "--mesh", "main.inp", "--out", "res", "--no-render", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "2 B31" in out.stdout and "corner nodes" in out.stdout
    b = core.load_study(tmp_path / "res")
    assert len(b.vertices) == 16
    out = cli("export", "res", "--format", "inp", "--variants", "2", "--out", "exp", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    text = (tmp_path / "exp" / "variant_0002.inp").read_text()
    assert "*INCLUDE" not in text and "*NODE, NSET=ALLNODES" in text          # the include inlined
    nodes = {n.node_id: n.xyz for n in core.geometry.decks.scan_nodes(text, "abaqus")}
    W = b.envelope.weights(b.vertices)
    moved = b.vertices + W @ b.displacements[1]
    ids = np.load(tmp_path / "res" / "study.npz")["node_ids"]
    np.testing.assert_allclose([nodes[int(i)] for i in ids], moved, atol=1e-9)
    out = cli("fit", "res", "--measured", "exp/variant_0002.inp", "--out", "fit", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    f = json.loads((tmp_path / "fit" / "fit.json").read_text())
    assert f["captured"] and f["residual_rms_mm"] < 0.01, f         # as the plain fit of its own vertices
