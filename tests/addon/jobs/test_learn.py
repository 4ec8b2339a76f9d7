"""``cli.py learn``: 40 measured parts drawn from a known covariance with three
dominant modes give those modes back; a preset with ``method = "learned"`` generates variants from the
learned distribution, with the share outside the zones as a design warning; bad input is refused."""

import json

import numpy as np
import pytest
from addon_helpers import ext
from cli_runner import PRESET
from cli_runner import run_cli as cli

# The command line and the engine only: run on the main Blender (make test skips it on the LTS runs).
pytestmark = pytest.mark.main_blender_only

core = ext("core")


def test_learn_a_batch_and_sample_from_it(tmp_path):
    assert cli("run", str(PRESET), "--out", "res", "--no-render", "--samples", "200", "--variants", "2",
               cwd=tmp_path).returncode == 0
    b = core.load_study(tmp_path / "res")
    env = b.envelope
    W = env.weights(b.vertices)
    # Three shape modes: smooth operation patterns, orthonormal as displacement fields of the part.
    P = np.stack([core.sampling.operations.pattern(env, k).ravel() for k in ("bend", "twist", "punch")], axis=1)
    _, Rm = np.linalg.qr(np.kron(W, np.eye(3)) @ P / np.sqrt(len(W)))
    modes = (P @ np.linalg.inv(Rm)).T.reshape(3, env.g, 3)
    sigma = np.array([1.0, 0.4, 0.15])     # distinct enough that 40 parts separate them (cos > 0.95 at 3 sigma)
    rng = np.random.default_rng(4)
    a = rng.normal(size=(40, 3)) * sigma
    parts = tmp_path / "measured"
    parts.mkdir()
    for i in range(40):
        dP = np.einsum("k,kgc->gc", a[i], modes)
        core.study.export.write_obj(parts / f"part_{i:02d}.obj", b.vertices + W @ dP, b.faces)   # the part's own mesh
    (parts / "notes.md").write_text("not a part")
    (parts / "readme.txt").write_text("how these parts were measured")   # a .txt that is no point cloud
    out = cli("learn", "res", "--measured", "measured", cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "not measured parts, left out: notes.md" in out.stdout
    assert "warning: readme.txt left out (it could not be read as a measured part" in out.stdout
    learned = np.load(tmp_path / "res" / "learn" / "learn.npz")
    assert set(learned.files) >= {"mean", "cov", "modes", "explained"}
    assert learned["modes"].shape[1:] == (env.g, 3) and learned["cov"].shape == (3 * env.g, 3 * env.g)
    true_shares = sigma ** 2 / np.sum(sigma ** 2)
    for k in range(3):              # compared as shapes of the part
        a_, b_ = (W @ learned["modes"][k]).ravel(), (W @ modes[k]).ravel()
        assert abs(a_ @ b_) / (np.linalg.norm(a_) * np.linalg.norm(b_)) > 0.95, k
        assert abs(learned["explained"][k] - true_shares[k]) < 0.10
    info = json.loads((tmp_path / "res" / "learn" / "learn.json").read_text())
    assert info["used"] == 40 and all(p["mode"] == "vertices" for p in info["parts"])
    html = (tmp_path / "res" / "learn" / "learn.html").read_text()
    assert html.count('alt="mode ') == len(learned["explained"]) and "of the shape variance" in html
    # A preset that samples the learned distribution.
    text = PRESET.read_text().replace('[sampling]', '[sampling]\nmethod = "learned"\nmodel = "res/learn/learn.npz"')
    text = "\n".join(ln for ln in text.splitlines() if not ln.strip().startswith(("method = \"gaussian\"",)))
    (tmp_path / "learned.toml").write_text(text)
    run = cli("run", "learned.toml", "--out", "fromlearn", "--no-render", "--samples", "2000", "--variants", "3",
              cwd=tmp_path)
    assert run.returncode == 0, run.stdout + run.stderr
    s = json.loads((tmp_path / "fromlearn" / "summary.json").read_text())
    assert s["settings"]["sampling"] == "learned" and s["learned"]["parts"] == 40
    share = s["learned"]["outside_zones_share"]
    assert 0.0 <= share <= 1.0
    assert (share > 0) == any(m.startswith("design warning") for m in s["messages"])
    D = core.load_study(tmp_path / "fromlearn").displacements
    assert D.shape == (3, env.g, 3) and not np.allclose(D, 0)
    # Bad input: a folder with one part, a missing model, a model for another envelope.
    (tmp_path / "one").mkdir()
    core.study.export.write_obj(tmp_path / "one" / "a.obj", b.vertices, b.faces)
    bad = cli("learn", "res", "--measured", "one", "--out", "l1", cwd=tmp_path)
    assert bad.returncode == 2 and "learning needs at least 2" in bad.stderr and not (tmp_path / "l1").exists()
    (tmp_path / "junk").mkdir()
    for name in ("a.txt", "b.txt"):
        (tmp_path / "junk" / name).write_text("no numbers here")
    bad = cli("learn", "res", "--measured", "junk", "--out", "l2", cwd=tmp_path)
    assert bad.returncode == 2 and "only 0 of the 2 files" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "l2").exists()
    (tmp_path / "nomodel.toml").write_text(text.replace('model = "res/learn/learn.npz"\n', ""))
    bad = cli("run", "nomodel.toml", "--out", "x1", "--no-render", cwd=tmp_path)
    assert bad.returncode == 2 and "needs sampling.model" in bad.stderr
    (tmp_path / "other.toml").write_text(text.replace("counts = [2, 3, 4]", "counts = [3, 3, 4]"))
    bad = cli("run", "other.toml", "--out", "x2", "--no-render", cwd=tmp_path)
    assert bad.returncode == 2 and "learned for 24 control points; this envelope has 36" in bad.stderr
