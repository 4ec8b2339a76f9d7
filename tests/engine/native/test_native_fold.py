"""The compiled tile kernels (core/native): the one-pass fold against numpy's four passes and a plain
whole-matrix computation (the same bits, on every shape of tile, with required, unrequired and
asymmetric vertices); the fused tiles (gemm_fold.c: products and fold in registers) against the
plain float64 answer within float32 rounding, and the same bits whatever the chunks, blocks,
threads and wide instruction set; a clear fallback to numpy when no library loads; the libraries
sent to Dask workers."""

import os
import sys

import numpy as np
import pytest

from core import Envelope, Tolerance, hinge_plate, native, solve_radii, vertex_normals
from core.analysis import tile_reductions as tile_kernel
from core.analysis.monte_carlo import monte_carlo
from core.analysis.tiles import TilePlan, Totals
from core.sampling.sampler import Sampler

KERNEL = native.fold_kernel()
#: Every library of this platform that runs here (the AVX2 one only on a CPU with AVX2).
RUNNABLE = [p for p in native.libraries() if native.runs_here(p)]


def test_the_compiled_fold_is_built_and_loads_here():
    # make test builds it (make native); a linux-x64 CI that ran numpy silently would hide a broken build
    assert sys.platform != "linux" or KERNEL is not None, native.describe()
    assert native.describe().startswith("native ("), native.describe()
    if native.PLATFORM == "linux-x64":
        assert [p.name for p in native.libraries()] == ["pse_native.so", "pse_native_avx2.so", "pse_native_avx512.so"]
        # the widest this CPU runs
        widest = "avx512" if native._has_avx512() else "avx2" if native._has_avx2() else None
        assert native.library_path().name == (f"pse_native_{widest}.so" if widest else "pse_native.so")


def test_pse_native_holds_the_x64_libraries_to_a_narrower_instruction_set(monkeypatch):
    if native.PLATFORM != "linux-x64":
        pytest.skip("the x86-64 libraries run on linux-x64 here")
    monkeypatch.setenv("PSE_NATIVE", "baseline")
    assert native.library_path().name == "pse_native.so" and native.describe() == "native (pse_native.so)"
    monkeypatch.setenv("PSE_NATIVE", "avx2")
    assert native.library_path().name == ("pse_native_avx2.so" if native._has_avx2() else "pse_native.so")
    monkeypatch.delenv("PSE_NATIVE")
    widest = native.library_path()
    monkeypatch.setenv("PSE_NATIVE", "on")
    assert native.library_path() == widest
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert native.gemm_fold_kernel() is None and native.fold_kernel() is None
    for unknown in ("avx-2", "avx512f", "fast"):          # never taken as another setting
        monkeypatch.setenv("PSE_NATIVE", unknown)
        with pytest.raises(ValueError, match=f"PSE_NATIVE='{unknown}' is not a setting"):
            native.fold_kernel()
        with pytest.raises(ValueError, match="is not a setting"):
            native.loader.install({})


def plan_for(V, rng, symmetric, required, g=8, vertex_block=96):
    """A tile plan for V vertices and g control points in blocks of ``vertex_block`` with random
    limits (``symmetric`` or not); ``required``: "all", "some" (60 %) or "block" (60 %, none in
    vertices 96-191)."""
    req = np.ones(V, bool) if required == "all" else rng.random(V) < 0.6
    if required == "block":
        req[96:192] = False
    upper = rng.uniform(0.3, 1.0, V)
    lower = -upper if symmetric else -rng.uniform(0.2, 1.2, V)
    lim = Tolerance(lower, upper, req).resolve(V)
    W = rng.random((V, g))
    W /= W.sum(axis=1, keepdims=True)
    N = rng.normal(size=(V, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    return TilePlan(W, N, lim, vertex_block=vertex_block), lim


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


def _study_runs(monkeypatch, settings):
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
    for setting in settings:
        monkeypatch.setenv("PSE_NATIVE", setting)
        runs.append(monte_carlo(W, N, lim, Sampler(radii, seed=3), 3000, keep=5, chunk=700))
    return runs


@pytest.mark.skipif(KERNEL is None, reason="no compiled fold for this machine")
def test_a_study_monte_carlo_is_the_same_with_and_without_the_compiled_fold(monkeypatch):
    # the fold alone (the fused kernel, which sums the products in its own order, held out)
    monkeypatch.setattr(tile_kernel, "FUSED_MAX_K", 0)
    a, b = _study_runs(monkeypatch, ("1", "0"))
    assert a.compute["fold"].startswith("native") and b.compute["fold"] == "numpy (PSE_NATIVE=0)"
    assert a.compute["tiles"] == b.compute["tiles"] == "numpy's GEMM, then the fold"
    assert a.compute["sampling"] == "numpy's draw, then the compiled rejection passes (pse_reject_scale)"
    assert b.compute["sampling"] == "numpy (rejection)"
    for name in ("rho", "dev_min", "dev_max", "exceed_prob", "dev_mean", "dev_std"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert 0 < a.yield_ < 1


@pytest.mark.skipif(native.gemm_fold_kernel() is None, reason="no compiled kernels for this machine")
def test_a_study_monte_carlo_with_the_fused_tiles_is_numpys_within_float32_rounding(monkeypatch):
    a, b = _study_runs(monkeypatch, ("1", "0"))
    assert a.compute["tiles"] == "fused (pse_gemm_fold)" and b.compute["tiles"] == "numpy's GEMM, then the fold"
    # rho and the extremes are float32 sums of 72 products: a few units of float32 rounding apart
    np.testing.assert_allclose(a.rho, b.rho, rtol=2e-6, atol=0)
    for name in ("dev_min", "dev_max"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=2e-6, atol=1e-7, err_msg=name)
    # the mean and variance are computed after the loop, the same way in both
    for name in ("dev_mean", "dev_std"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    # counts can differ only for a sample within rounding of its limit; none is this close here
    near = np.abs(b.rho - 1) < 1e-5
    assert not near.any() and np.array_equal(a.conform, b.conform) and 0 < a.yield_ < 1
    np.testing.assert_array_equal(a.exceed_prob, b.exceed_prob)


def test_no_library_or_a_broken_one_falls_back_to_numpy_and_says_why(monkeypatch, tmp_path):
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert native.fold_kernel() is None and native.describe() == "numpy (PSE_NATIVE=0)"
    monkeypatch.delenv("PSE_NATIVE")
    monkeypatch.setattr(native, "LIB_DIR", tmp_path)
    assert native.fold_kernel() is None and native.describe().startswith("numpy (no compiled kernels for")
    if native.PLATFORM:
        ext = native._EXT[native.PLATFORM.split("-")[0]]
        broken = tmp_path / "broken"                   # the choice is made once a process per folder
        monkeypatch.setattr(native, "LIB_DIR", broken)
        (broken / native.PLATFORM).mkdir(parents=True)
        (broken / native.PLATFORM / ("pse_native" + ext)).write_text("not a library")
        for wide in ("avx2", "avx512"):
            (broken / native.PLATFORM / (f"pse_native_{wide}" + ext)).write_text("not a library")
        assert native.fold_kernel() is None
        assert "does not load" in native.describe()


def test_every_platforms_library_is_built_for_its_machine_and_exports_every_kernel():
    """The libraries this machine cannot run: the right file format and CPU, and every function."""
    import struct

    from core.native import loader
    names = [n.encode() for n in (*loader.EXPORTS, *loader.VERSIONS)]           # the loader's own table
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
    assert all(len(v) == (1 if k == "macos-arm64" else 3) for k, v in found.items()), found


def test_libraries_sent_to_a_machine_without_this_package_install_once_and_open(monkeypatch, tmp_path):
    """core.analysis.cluster sends native.packed() with the plan; a worker that cannot import this
    package opens the library its CPU runs with loader.install (by value, self-contained)."""
    import tempfile

    from core.native import loader
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.setattr(loader, "_INSTALLED", {})
    packed = native.packed()
    assert set(packed) == {f"{p.parent.name}/{p.name}" for p in native.LIB_DIR.glob("*/pse_native*")}
    lib, name = loader.install(packed)
    if native.library_path() is None:
        assert lib is None
        return
    assert name == native.library_path().name and lib.pse_gemm_fold_work(8, 72) > 0
    (folder,) = tmp_path.iterdir()                  # one private folder of this process
    assert folder.name.startswith("pse_variation_native_") and (folder.stat().st_mode & 0o777) == 0o700
    assert folder.stat().st_uid == os.getuid()
    assert sorted(p.name for p in (folder / native.PLATFORM).iterdir()) == [p.name for p in native.libraries()]
    assert loader.install(packed) == (lib, name)    # once a process
    # another process (or another user) cannot have put its library there first: an install in a
    # fresh process state takes a new folder of its own
    installed = loader._INSTALLED
    monkeypatch.setattr(loader, "_INSTALLED", {})
    assert loader.install(packed)[1] == name and len(list(tmp_path.iterdir())) == 2
    monkeypatch.setattr(loader, "_INSTALLED", installed)
    # the fused tiles of the sent library are this process's bits
    rng = np.random.default_rng(5)
    plan, _ = plan_for(250, rng, True, "some")
    X = (rng.normal(size=(9, 24)) * 2.0).astype(np.float32)
    runs = []
    for fused in ((lib.pse_gemm_fold, lib.pse_gemm_fold_work), native.gemm_fold_kernel()):
        totals = tile_kernel.empty_totals(plan.V)
        work = tile_kernel.fused_work(fused, len(X), 24)
        buf = np.empty((len(X), plan.vertex_block), dtype=np.float32)
        runs.append((tile_kernel.rho_of_blocks(plan.data, X, totals, buf, fused=fused, work=work), totals))
    assert np.array_equal(runs[0][0], runs[1][0]) and all(map(np.array_equal, runs[0][1], runs[1][1]))
    # a library that does not load, or none for this platform, or PSE_NATIVE=0: numpy, saying why
    monkeypatch.setattr(loader, "_INSTALLED", {})
    broken = {key: b"not a library" for key in packed}
    assert loader.install(broken)[0] is None and "do not load here" in loader.install(broken)[1]
    other = {key: data for key, data in packed.items() if not key.startswith(native.PLATFORM)}
    assert loader.install(other) == (None, f"no compiled kernels for {native.PLATFORM} were sent")
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert loader.install(packed) == (None, "PSE_NATIVE=0")


# The fused tiles (gemm_fold.c)

def fused_fold(plan, X, library, chunk=None):
    """rho and totals of samples X through the fused kernel of ``library``, ``chunk`` samples a call."""
    lib = native.load(library)
    fused = (lib.pse_gemm_fold, lib.pse_gemm_fold_work)
    totals = tile_kernel.empty_totals(plan.V)
    chunk = chunk or len(X)
    buf = np.empty((chunk, plan.vertex_block), dtype=np.float32)
    work = tile_kernel.fused_work(fused, chunk, X.shape[1])
    rho = np.concatenate([tile_kernel.rho_of_blocks(plan.data, X[s:s + chunk], totals, buf, fused=fused, work=work)
                          for s in range(0, len(X), chunk)])
    return rho, totals


@pytest.mark.parametrize("library", RUNNABLE, ids=lambda p: p.name)
@pytest.mark.parametrize("symmetric", [True, False])
@pytest.mark.parametrize("required", ["all", "some", "block"])
@pytest.mark.parametrize("q", [1, 5, 37])
def test_the_fused_tiles_are_the_plain_answer_within_float32_rounding(library, symmetric, required, q):
    rng = np.random.default_rng([q, int(symmetric), len(required), 7])
    V, g = 250, 8                      # blocks of 96, 96 and 58: whole strips and a partial one
    plan, lim = plan_for(V, rng, symmetric, required, g=g, vertex_block=96)
    X = (rng.normal(size=(q, 3 * g)) * 2.0).astype(np.float32)
    rho, (vmax, vmin, exc) = fused_fold(plan, X, library)
    A = np.concatenate(plan.A_blocks, axis=1).astype(float)
    D = X.astype(float) @ A                               # exact to 1e-16: the plain answer
    bound = 4 * 3 * g * np.finfo(np.float32).eps * (np.abs(X).astype(float) @ np.abs(A))   # float32 sums
    assert np.all(np.abs(vmax - D.max(axis=0)) <= bound.max(axis=0))
    assert np.all(np.abs(vmin - D.min(axis=0)) <= bound.max(axis=0))
    req = lim.required
    ratio = plan.ratio.astype(float)
    terms = np.maximum(D, -D * ratio)
    slack = (bound * np.maximum(1, ratio))[:, req]
    assert np.all(np.abs(rho - terms[:, req].max(axis=1)) <= slack.max(axis=1))
    # counts: between those of the limits moved in and out by the rounding bound
    hi = np.where(req, ((terms - bound * np.maximum(1, ratio)) > 1).sum(axis=0), 0)
    lo = np.where(req, ((terms + bound * np.maximum(1, ratio)) > 1).sum(axis=0), 0)
    assert np.all(hi <= exc) and np.all(exc <= lo) and exc.sum() > 0
    assert not exc[~req].any()


@pytest.mark.parametrize("library", RUNNABLE, ids=lambda p: p.name)
def test_the_fused_tiles_give_the_same_bits_for_any_chunks_blocks_and_threads(library):
    rng = np.random.default_rng(11)
    V, g = 700, 24
    X = (rng.normal(size=(53, 3 * g)) * 2.0).astype(np.float32)
    runs = []
    for vertex_block, chunk in ((96, None), (700, 20), (32, 7), (250, 53)):
        rng_p = np.random.default_rng(3)                  # the same plan each time, other blocks
        plan, _ = plan_for(V, rng_p, False, "block", g=g, vertex_block=vertex_block)
        runs.append(fused_fold(plan, X, library, chunk))
    rho0, tot0 = runs[0]
    for rho, tot in runs[1:]:
        assert np.array_equal(rho, rho0) and all(np.array_equal(a, b) for a, b in zip(tot, tot0))
    # and through the plan's threads (this machine's library), in two workers
    if library == native.library_path():
        plan, _ = plan_for(V, np.random.default_rng(3), False, "block", g=g)
        for workers in (1, 2):
            t = Totals.empty(V)
            with plan.running(chunk=20, workers=workers) as run:
                rho = run(X, t)
            assert np.array_equal(rho, rho0) and all(np.array_equal(a, b) for a, b in zip(t.arrays(), tot0))


def test_the_fused_kernel_is_taken_for_small_control_nets_only(monkeypatch):
    rng = np.random.default_rng(0)
    small, _ = plan_for(200, rng, True, "all")
    large, _ = plan_for(200, rng, True, "all", g=180)                  # 3g = 540
    fused = native.gemm_fold_kernel()
    if fused is None:
        assert small.tiles() == "numpy's GEMM, then the fold"
        return
    assert tile_kernel.uses_fused(small.data, fused) and small.tiles() == "fused (pse_gemm_fold)"
    assert not tile_kernel.uses_fused(large.data, fused) and large.tiles() == "numpy's GEMM, then the fold"
    assert not tile_kernel.uses_fused(small.data, None)
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert small.tiles() == "numpy's GEMM, then the fold"


def test_the_avx2_and_avx512_builds_give_the_same_bits():
    """Both sum each deviation with the same fused multiply-adds in the same order, so a cluster of
    machines with and without AVX-512 agrees bit for bit (the SSE baseline has no FMA)."""
    wide = [p for p in RUNNABLE if "avx" in p.name]
    if len(wide) < 2:
        pytest.skip("needs a CPU with AVX-512")
    rng = np.random.default_rng(1)
    plan, _ = plan_for(700, rng, False, "some", g=24, vertex_block=512)
    X = (rng.normal(size=(100, 72)) * 2.0).astype(np.float32)
    (rho_a, tot_a), (rho_b, tot_b) = (fused_fold(plan, X, p) for p in wide)
    assert np.array_equal(rho_a, rho_b) and all(np.array_equal(a, b) for a, b in zip(tot_a, tot_b))


def test_a_library_missing_an_export_is_not_used_and_the_study_says_so(monkeypatch, tmp_path):
    """A stale build (a library that loads but lacks a function the loader expects) falls back to
    numpy with a note: the study completes with the same results."""
    import ctypes

    from core.native import loader
    path = native.library_path()
    if path is None:
        pytest.skip("no compiled kernels for this machine")
    real_cdll = ctypes.CDLL

    class Stale:                                    # the real library with one export missing
        def __init__(self, name):
            self._lib = real_cdll(name)

        def __getattr__(self, symbol):
            if symbol == "pse_tensor3":
                raise AttributeError(symbol)
            return getattr(self._lib, symbol)

    monkeypatch.setattr(ctypes, "CDLL", Stale)
    with pytest.raises(OSError, match="lacks pse_tensor3: a stale build"):
        loader.open_library(path)
    native.load.cache_clear()
    native._chosen.cache_clear()
    try:
        assert native.tensor_kernel() is None and native.fold_kernel() is None
        assert "lacks pse_tensor3" in native.problem() and "lacks pse_tensor3" in native.describe()
        from core import StudyConfig, run_study
        part = hinge_plate(spacing=6.0)
        cfg = StudyConfig.from_dict({"sampling": {"samples": 400, "variants": 2}})
        stale = run_study(cfg, part.vertices, part.faces)
        assert any("compiled kernels are not used" in m and "pse_tensor3" in m for m in stale.messages)
        assert stale.mc.compute["fold"].startswith("numpy") and "lacks pse_tensor3" in stale.mc.compute["fold"]
        monkeypatch.setattr(ctypes, "CDLL", real_cdll)
        native.load.cache_clear()
        native._chosen.cache_clear()
        assert native.problem() is None
        monkeypatch.setenv("PSE_NATIVE", "0")        # numpy by choice: the same bits as the fallback
        fresh = run_study(cfg, part.vertices, part.faces)
        assert np.array_equal(stale.radii, fresh.radii) and np.array_equal(stale.mc.rho, fresh.mc.rho)
    finally:
        monkeypatch.setattr(ctypes, "CDLL", real_cdll)
        native.load.cache_clear()
        native._chosen.cache_clear()
