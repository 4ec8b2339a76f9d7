"""The Monte Carlo on a Dask distributed cluster: identical results to the single process."""

from pathlib import Path

import numpy as np
import pytest

distributed = pytest.importorskip("distributed")

from core import StudyConfig, hinge_plate, run_study  # noqa: E402
from core.analysis.cluster import SchedulerError, client_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]
ARRAYS = ("rho", "dev_mean", "dev_std", "dev_min", "dev_max", "exceed_prob", "cp", "cpk", "mean_x", "cov_x",
          "displacements", "measure_values")


@pytest.fixture(scope="module")
def part():
    return hinge_plate(spacing=3.0)


def _config(**kw):
    # Calibration to a target yield runs the Monte Carlo three times (calibration, fresh check) and
    # the eta table once more: every path that goes to the cluster.
    return StudyConfig.from_toml(ROOT / "presets/statistical_six_sigma.toml",
                                 **{"samples": 6000, "variants": 6, "chunk": 700, **kw})


def test_one_two_and_four_workers_give_the_single_process_results(part):
    local = run_study(_config(), part.vertices, part.faces, part.groups)
    assert local.mc.compute["scheduler"] is None
    assert local.config.sampling.target_yield is not None
    for n in (1, 2, 4):
        with distributed.LocalCluster(n_workers=n, threads_per_worker=1, dashboard_address=None,
                                      processes=True) as cluster:
            addr = cluster.scheduler_address
            res = run_study(_config(**{"compute.scheduler": addr}), part.vertices, part.faces, part.groups)
            client_for(addr).close()
        fold = res.mc.compute.pop("fold")
        assert res.mc.compute == {"scheduler": addr, "workers": n, "tasks": 2,
                                   "sampling": local.mc.compute["sampling"]}
        # the workers are on this machine, beside this package: they fold as this process does
        assert fold == [local.mc.compute["fold"]], fold
        for name in ARRAYS:
            a, b = getattr(local.mc, name), getattr(res.mc, name)
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12, err_msg=f"{n} workers: {name}")
        np.testing.assert_array_equal(res.radii, local.radii)
        assert res.calibration_factor == local.calibration_factor
        assert res.check == local.check
        assert res.eta_rows == local.eta_rows
        s, t = res.summary(), local.summary()
        assert s["yield"] == t["yield"] and s["risk"] == t["risk"] and s["compute"]["workers"] == n


def test_an_unreachable_or_malformed_scheduler_is_refused_clearly():
    with pytest.raises(SchedulerError, match="cannot reach the Dask scheduler at tcp://127.0.0.1:9"):
        client_for("tcp://127.0.0.1:9")
    with pytest.raises(ValueError, match="compute.scheduler must be a Dask scheduler address"):
        _config(**{"compute.scheduler": "localhost"})
    with pytest.raises(ValueError, match="unknown key 'address' in \\[compute\\]"):
        StudyConfig.from_dict({"compute": {"address": "tcp://a:1"}})


def test_a_scheduler_without_workers_and_the_engines_command_line(tmp_path):
    import subprocess
    import sys
    with distributed.LocalCluster(n_workers=0, dashboard_address=None) as cluster:
        with pytest.raises(SchedulerError, match="has no workers"):
            client_for(cluster.scheduler_address)
    out = subprocess.run([sys.executable, "-m", "core", "run", str(ROOT / "presets/worst_case.toml"), "--out",
                          str(tmp_path / "res"), "--scheduler", "tcp://127.0.0.1:9"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "cannot reach the Dask scheduler" in out.stderr
    assert "Traceback" not in out.stderr and not (tmp_path / "res").exists()


def test_a_plan_goes_to_the_workers_once_for_all_its_analyses(part):
    from core import Envelope, Tolerance, solve_radii, vertex_normals
    from core.analysis.monte_carlo import monte_carlo
    from core.analysis.tiles import TilePlan
    from core.sampling.sampler import Sampler
    V, N = part.vertices, vertex_normals(part.vertices, part.faces)
    env = Envelope.around(V, counts=(2, 3, 4), padding=0.02)
    W = env.weights(V)
    lim = Tolerance.symmetric(1.0).resolve(len(V))
    r = solve_radii(env, V, N, lim, max_radius=10.0, weights=W).radii
    plan = TilePlan(W, N, lim)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        addr = cluster.scheduler_address
        client = client_for(addr)
        sent = []
        scatter = client.scatter
        client.scatter = lambda *a, **k: sent.append(1) or scatter(*a, **k)
        try:
            runs = [monte_carlo(W, N, lim, Sampler(r, seed=s), 1500, scheduler=addr, plan=plan) for s in (1, 2, 1)]
        finally:
            client.scatter = scatter
            client.close()
    assert len(sent) == 1
    np.testing.assert_array_equal(runs[0].rho, runs[2].rho)
    local = monte_carlo(W, N, lim, Sampler(r, seed=2), 1500)
    np.testing.assert_array_equal(runs[1].rho, local.rho)
    with pytest.raises(ValueError, match="tile plan is for"):
        monte_carlo(W[:10], N[:10], Tolerance.symmetric(1.0).resolve(10), Sampler(r, seed=0), 10, plan=plan)
