"""`run --scheduler`: the Monte Carlo on a Dask cluster whose workers have no copy of PSE Variation."""

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from addon_helpers import ext
from cli_runner import PRESET, run_cli
from mesh_files import write_stl

pytest.importorskip("distributed")
pytestmark = pytest.mark.main_blender_only        # the command line and the engine only

core = ext("core")
BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and one worker as separate processes, started from an empty folder with no
    PYTHONPATH: the worker cannot import this repository."""
    where = tmp_path_factory.mktemp("dask")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "BLENDER_USER_RESOURCES")}
    port = _free_port()
    addr = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], cwd=where, env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)]
    procs.append(subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--no-dashboard"],
                                  cwd=where, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    from distributed import Client
    deadline = time.time() + 60
    while True:
        try:
            with Client(addr, timeout=5) as c:
                if c.scheduler_info()["workers"]:
                    probe = c.run(lambda: __import__("importlib.util").util.find_spec("core"))
                    break
        except OSError:
            pass
        if time.time() > deadline:
            raise RuntimeError("the Dask test cluster did not start")
        time.sleep(0.5)
    assert all(spec is None for spec in probe.values()), "the worker must not see this repository"
    yield addr
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait(timeout=30)


def test_run_on_the_cluster_equals_the_local_run(cluster, tmp_path):
    part = core.hinge_plate(spacing=4.0)
    write_stl(tmp_path / "plate.stl", part.vertices, part.faces)
    common = ["--mesh", "plate.stl", "--samples", "3000", "--variants", "4", "--no-render"]
    local = run_cli("run", PRESET, *common, "--out", "local", cwd=tmp_path)
    assert local.returncode == 0, local.stderr
    remote = run_cli("run", PRESET, *common, "--out", "remote", "--scheduler", cluster, cwd=tmp_path)
    assert remote.returncode == 0, remote.stderr
    assert f"Monte Carlo on the Dask cluster at {cluster} (1 workers)" in remote.stdout
    a = json.loads((tmp_path / "local" / "summary.json").read_text())
    b = json.loads((tmp_path / "remote" / "summary.json").read_text())
    assert b["compute"]["scheduler"] == cluster and b["compute"]["workers"] == 1
    assert a["compute"]["scheduler"] is None
    # the worker cannot import this package: it runs the libraries the client sent, the same bits
    if a["compute"]["fold"].startswith("native ("):
        assert b["compute"]["fold"] == [a["compute"]["fold"][:-1] + ", sent by the client)"], b["compute"]["fold"]
    for key in ("yield", "rho", "deviation_mm", "risk", "eta_table", "zones"):
        assert a[key] == b[key], key
    za, zb = np.load(tmp_path / "local" / "study.npz"), np.load(tmp_path / "remote" / "study.npz")
    for name in ("rho", "dev_max", "dev_min", "dev_std", "exceed_prob", "displacements"):
        np.testing.assert_array_equal(za[name], zb[name], err_msg=name)


def test_an_unreachable_scheduler_exits_2_before_any_work(tmp_path):
    out = run_cli("run", PRESET, "--samples", "300", "--no-render", "--out", "res",
                  "--scheduler", f"tcp://127.0.0.1:{_free_port()}", cwd=tmp_path)
    assert out.returncode == 2, out.stderr
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:" in out.stderr
    assert "Traceback" not in out.stderr
    assert not (tmp_path / "res").exists()
    bad = run_cli("run", PRESET, "--no-render", "--out", "res", "--scheduler", "localhost:8786", cwd=tmp_path)
    assert bad.returncode == 2 and "compute.scheduler must be a Dask scheduler address" in bad.stderr
    assert not (tmp_path / "res").exists()
