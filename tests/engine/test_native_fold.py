"""The compiled one-pass fold (core/native) against numpy's four passes and a plain whole-matrix
computation: the same bits, on every shape of tile, with required, unrequired and asymmetric
vertices; and a clear fallback to numpy when no library loads."""

import sys

import numpy as np
import pytest

from core import Envelope, Tolerance, hinge_plate, native, solve_radii, tile_kernel, vertex_normals
from core.analysis import monte_carlo
from core.mc_tiles import TilePlan
from core.sampling import Sampler

KERNEL = native.fold_kernel()
#: Every library of this platform that runs here (the AVX2 one only on a CPU with AVX2).
RUNNABLE = [p for p in native.libraries() if "avx2" not in p.name or native._has_avx2()]


def test_the_compiled_fold_is_built_and_loads_here():
    # make test builds it (make native); a linux-x64 CI that ran numpy silently would hide a broken build
    assert sys.platform != "linux" or KERNEL is not None, native.describe()
    assert native.describe().startswith("native ("), native.describe()
    if native.PLATFORM == "linux-x64":
        assert [p.name for p in native.libraries()] == ["pse_native.so", "pse_native_avx2.so"]


def plan_for(V, rng, symmetric, required):
    """A tile plan for V vertices in blocks of 96 with random limits (``symmetric`` or not);
    ``required``: "all", "some" (60 %) or "block" (60 %, none in the second block)."""
    req = np.ones(V, bool) if required == "all" else rng.random(V) < 0.6
    if required == "block":
        req[96:192] = False
    upper = rng.uniform(0.3, 1.0, V)
    lower = -upper if symmetric else -rng.uniform(0.2, 1.2, V)
    lim = Tolerance(lower, upper, req).resolve(V)
    W = rng.random((V, 8))
    W /= W.sum(axis=1, keepdims=True)
    N = rng.normal(size=(V, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return TilePlan(W, N, lim, vertex_block=96), lim


def fold_all(plan, X, kernel):
    totals = tile_kernel.empty_totals(plan.V)
    buf = np.empty((len(X), plan.vertex_block), dtype=np.float32)
    rho = tile_kernel.rho_of_blocks(plan.data, X, totals, buf, kernel=kernel)
    return rho, totals


@pytest.mark.parametrize("library", RUNNABLE, ids=lambda p: p.name)
@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("required", ["all", "some", "block"])
@pytest.mark.parametrize("q", [1, 3, 4, 37])
def test_the_compiled_fold_gives_numpys_bits_and_the_plain_answer(library, symmetric, required, q):
    rng = np.random.default_rng([q, int(symmetric), len(required)])
    V = 250                                # blocks of 96, 96 and 58: lanes of 16 and a remainder
    plan, lim = plan_for(V, rng, symmetric, required)
    # a spread that puts many samples over their limits, so the exceedance rows are read
    X = (rng.normal(size=(q, 24)) * 2.0).astype(np.float32)
    rho_c, (vmax_c, vmin_c, exc_c) = fold_all(plan, X, native.load(library).pse_fold_tile)
    rho_n, (vmax_n, vmin_n, exc_n) = fold_all(plan, X, None)
    assert np.array_equal(rho_c, rho_n) and np.array_equal(vmax_c, vmax_n) and np.array_equal(vmin_c, vmin_n)
    assert np.array_equal(exc_c, exc_n)
    # the plain answer from the whole (q, V) matrix of scaled deviations d / upper (float32)
    D = np.concatenate([X @ A for A in plan.A_blocks], axis=1)
    assert np.array_equal(vmax_c, D.max(axis=0)) and np.array_equal(vmin_c, D.min(axis=0))
    req = lim.required
    over = (D > 1) | (-D * plan.ratio > 1)
    assert np.array_equal(exc_c, np.where(req, over.sum(axis=0), 0))
    terms = np.maximum(D[:, req], -D[:, req] * plan.ratio[req])
    assert np.array_equal(rho_c, terms.max(axis=1).astype(float))
    assert exc_c.sum() > 0
    assert plan.block_any[1] == (required != "block")


@pytest.mark.skipif(KERNEL is None, reason="no compiled fold for this machine")
def test_a_study_monte_carlo_is_the_same_with_and_without_the_compiled_fold(monkeypatch):
    part = hinge_plate(spacing=3.0)
    V = part.vertices
    N = vertex_normals(V, part.faces)
    env = Envelope.around(V, counts=(2, 3, 4), padding=0.02)
    W = env.weights(V)
    n = len(V)
    tol = Tolerance(-np.full(n, 0.6), np.full(n, 0.9), np.arange(n) % 5 > 0)
    radii = solve_radii(env, V, N, tol, mode="statistical", max_radius=10.0, weights=W).radii
    lim = tol.resolve(n)
    runs = []
    for setting in ("1", "0"):
        monkeypatch.setenv("PSE_NATIVE", setting)
        runs.append(monte_carlo(W, N, lim, Sampler(radii, seed=3), 3000, keep=5, chunk=700))
    a, b = runs
    assert a.compute["fold"].startswith("native") and b.compute["fold"] == "numpy (PSE_NATIVE=0)"
    for name in ("rho", "dev_min", "dev_max", "exceed_prob", "dev_mean", "dev_std"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert 0 < a.yield_ < 1


def test_no_library_or_a_broken_one_falls_back_to_numpy_and_says_why(monkeypatch, tmp_path):
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert native.fold_kernel() is None and native.describe() == "numpy (PSE_NATIVE=0)"
    monkeypatch.delenv("PSE_NATIVE")
    monkeypatch.setattr(native, "LIB_DIR", tmp_path)
    assert native.fold_kernel() is None and native.describe().startswith("numpy (no compiled kernels for")
    if native.PLATFORM:
        ext = native._EXT[native.PLATFORM.split("-")[0]]
        (tmp_path / native.PLATFORM).mkdir()
        (tmp_path / native.PLATFORM / ("pse_native" + ext)).write_text("not a library")
        if native._has_avx2():
            (tmp_path / native.PLATFORM / ("pse_native_avx2" + ext)).write_text("not a library")
        assert native.fold_kernel() is None
        assert "does not load" in native.describe()


def test_every_platforms_library_is_built_for_its_machine_and_exports_every_kernel():
    """The libraries this machine cannot run: the right file format and CPU, and every function."""
    import struct
    names = [b"pse_fold_tile", b"pse_orient_pairs", b"pse_orient_walk", b"pse_area_normals",
             b"pse_unit_normals", b"pse_tensor3", b"pse_fold_version", b"pse_orient_version",
             b"pse_area_version", b"pse_tensor_version", b"pse_reject_scale", b"pse_reject_version"]
    found = {}
    for path in sorted(native.LIB_DIR.glob("*/pse_native*")):
        data = path.read_bytes()
        plat = path.parent.name
        if plat.startswith("linux"):
            assert data[:4] == b"\x7fELF" and struct.unpack("<H", data[18:20])[0] == 62      # x86-64
        elif plat.startswith("windows"):
            pe = struct.unpack("<I", data[60:64])[0]
            assert data[:2] == b"MZ" and data[pe:pe + 4] == b"PE\0\0"
            assert struct.unpack("<H", data[pe + 4:pe + 6])[0] == 0x8664                       # x86-64
        else:
            magic, cpu = struct.unpack("<Ii", data[:8])
            assert magic == 0xFEEDFACF and cpu == {"macos-arm64": 0x0100000C, "macos-x64": 0x01000007}[plat]
        assert all(n in data for n in names), (path, [n for n in names if n not in data])
        found.setdefault(plat, []).append(path.name)
    assert sorted(found) == ["linux-x64", "macos-arm64", "macos-x64", "windows-x64"], found
    assert all(len(v) == (1 if k == "macos-arm64" else 2) for k, v in found.items()), found
