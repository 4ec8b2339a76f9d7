"""numpy's standard normals reproduced by the compiled kernel (core/sampling/ziggurat.py, core/native/sampling.c):
the tables read from numpy's generator against the ziggurat's own mathematics, the kernel's normals
against numpy's bit for bit, and the check that refuses tables that are not numpy's."""

import math

import numpy as np
import pytest

from core import native
from core.sampling import ziggurat

pytestmark = pytest.mark.skipif(native.reject_kernel() is None, reason="no compiled kernels for this machine")

MAG = 2.0 ** 52


def test_the_pcg64_words_and_output_are_numpys():
    bg = np.random.PCG64(np.random.SeedSequence(7, spawn_key=(3,)))
    w = [int(v) for v in ziggurat.pcg64_words(bg)]
    state, inc = w[0] | (w[1] << 64), w[2] | (w[3] << 64)
    mine = []
    for _ in range(50):
        state = (state * ziggurat._MULT + inc) & ziggurat._M128
        mine.append(ziggurat._output(state))
    assert mine == [int(v) for v in bg.random_raw(50)]


def test_the_tables_are_a_256_layer_ziggurat_of_the_normal_density():
    """Independent of numpy: the layers' edges x_i = 2^52 wi[i] rise to r, fi is exp(-x^2 / 2) at
    them (within an ulp), ki is the ratio of neighbouring edges, and every layer has the same area."""
    t = ziggurat.tables()
    assert t is not None
    wi, fi, (r, inv_r) = t.real[:256], t.real[256:512], t.real[512:]
    x = wi * MAG
    assert np.all(np.diff(x[1:]) > 0) and x[255] == pytest.approx(r, rel=1e-15)
    assert r == pytest.approx(3.6541528853610088, rel=1e-15)          # Marsaglia and Tsang's 256-layer r
    assert inv_r == pytest.approx(1.0 / r, rel=3e-16)
    dens = np.exp(-0.5 * x[1:] ** 2)
    assert fi[0] == 1.0 and np.all(np.abs(fi[1:] - dens) <= np.spacing(dens))
    ratio = np.floor(x[1:255] / x[2:256] * MAG).astype(np.uint64)
    assert np.all(np.abs(t.ki[2:].astype(float) - ratio.astype(float)) <= 1) and t.ki[1] == 0
    area = x[2:] * (fi[1:255] - fi[2:])                                # the rectangles of layers 2..255
    assert np.ptp(area) / area.mean() < 1e-9
    tail = r * math.exp(-0.5 * r * r) + math.sqrt(math.pi / 2) * math.erfc(r / math.sqrt(2))
    assert area.mean() == pytest.approx(tail, rel=1e-9)                # the base layer: rectangle + tail
    assert x[0] == pytest.approx(tail / math.exp(-0.5 * r * r), rel=1e-9)
    assert t.ki[0] / MAG == pytest.approx(r / x[0], rel=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 12345])
def test_the_kernels_normals_are_numpys_bit_for_bit(seed):
    """A million normals: about 7000 wedge tests and 260 draws in the tail."""
    t = ziggurat.tables()
    bg = np.random.PCG64(seed)
    words = ziggurat.pcg64_words(bg)
    n = 1_000_000
    want = np.random.Generator(bg).standard_normal(n)
    got = np.empty(n)
    native.reject_kernel().pse_normal_fill(n, got.ctypes.data, words.ctypes.data, *t.args())
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
    assert np.array_equal(words, ziggurat.pcg64_words(bg))
    assert np.sum(np.abs(want) > t.real[512]) > 100                   # the tail was taken


def test_tables_that_are_not_numpys_are_refused():
    t = ziggurat.tables()
    ki, wi, fi = t.ki, t.real[:256], t.real[256:512]
    r, inv_r = t.real[512:]
    wide = wi.copy()
    wide[100] = np.nextafter(wide[100], 1.0)                           # one layer an ulp wider
    assert ziggurat._confirm(ziggurat.Tables(ki, wi, fi, r, inv_r, t.exp, t.log1p))
    assert not ziggurat._confirm(ziggurat.Tables(ki, wide, fi, r, inv_r, t.exp, t.log1p))
    assert not ziggurat._confirm(ziggurat.Tables(ki, wi, fi, np.nextafter(r, 4.0), inv_r, t.exp, t.log1p))


def test_without_the_kernel_or_the_tables_numpys_draw_gives_the_same_samples(monkeypatch):
    """PSE_NATIVE=0 is not remembered as "no tables"; a probe that fails (another numpy's state
    layout, say) leaves the compiled passes over numpy's draw, with the same samples."""
    from core.sampling.sampler import Sampler
    radii = np.linspace(0.2, 1.5, 30)
    want = Sampler(radii, seed=9).draw(1500)
    monkeypatch.setenv("PSE_NATIVE", "0")
    assert ziggurat.tables() is None
    monkeypatch.delenv("PSE_NATIVE")
    assert ziggurat.tables() is not None

    def broken():
        raise KeyError("state")

    monkeypatch.setattr(ziggurat, "_probe_tables", broken)
    ziggurat._confirmed_tables.cache_clear()
    try:
        assert ziggurat.tables() is None
        s = Sampler(radii, seed=9)
        assert s.path.startswith("numpy's draw, then the compiled rejection passes")
        got = s.draw(1500)
    finally:
        monkeypatch.undo()
        ziggurat._confirmed_tables.cache_clear()
    assert ziggurat.tables() is not None
    assert np.array_equal(got.view(np.uint64), want.view(np.uint64))
