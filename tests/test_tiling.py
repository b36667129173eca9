"""Parametric-plane tiling: minimum-error cuts, tiles, consistency across stacks, any output size."""
import itertools

import numpy as np
import pytest

from btfstudio.core.models import tiling
from btfstudio.core.errors import InputError


def test_dp_cut_is_the_exact_minimum(rng):
    E = rng.random((5, 4))
    best = min(sum(E[j, c[j]] for j in range(5)) for c in itertools.product(range(4), repeat=5)
               if all(abs(c[j] - c[j - 1]) <= 1 for j in range(1, 5)))
    c = tiling.min_cut_dp(E)
    assert np.all(np.abs(np.diff(c)) <= 1)
    assert E[np.arange(5), c].sum() == pytest.approx(best)


def test_oscillating_search_improves_and_finds_a_clear_valley(rng):
    E = rng.random((30, 9)) + 1.0
    E[:, 6] = 0.0  # a zero-error column
    c0 = np.full(30, 4)
    c = tiling.min_cut_oscillating(E, max_shift=3)
    assert tiling.path_cost(E, c) <= tiling.path_cost(E, c0)
    assert tiling.path_cost(E, c) == pytest.approx(0.0)
    assert np.all(c == 6)
    with pytest.raises(InputError):
        tiling.min_cut(E, "nope")


def _periodic_planes(n=48, seed=0):
    rng = np.random.default_rng(seed)
    f = np.fft.fft2(rng.normal(size=(n, n, 3)), axes=(0, 1))
    k = np.fft.fftfreq(n)[:, None] ** 2 + np.fft.fftfreq(n)[None, :] ** 2
    return np.real(np.fft.ifft2(f / (1 + 400 * k)[..., None], axes=(0, 1)))


@pytest.mark.parametrize("method", ["dp", "oscillating"])
def test_tiles_are_seamless_and_consistent(method):
    P = _periodic_planes()
    ts = tiling.make_tiles(P, 5, method=method, seed=1)
    assert ts.n_tiles == 5 and ts.tile_size == 36
    H, W = P.shape[:2]
    # every tile pixel comes from the source; tiles share the template border
    assert ts.a.min() >= 0 and ts.b.max() < H * W
    for k in range(1, 5):
        assert np.array_equal(ts.b[k][0], ts.b[0][0]) and np.array_equal(ts.b[k][:, -1], ts.b[0][:, -1])
    # applied to another stack (e.g. another parametric plane) the same cuts give the same layout
    Q = np.arange(H * W, dtype=np.float32).reshape(H, W)
    tiles_q = ts.apply(Q)
    assert np.allclose(tiles_q[0], ts.a[0])
    # any output size
    for h, w in ((10, 13), (100, 77)):
        out = ts.synthesize(P, h, w, seed=3)
        assert out.shape == (h, w, 3) and np.isfinite(out).all()
    a = ts.synthesize(P, 64, seed=3)
    assert np.array_equal(a, ts.synthesize(P, 64, seed=3))
    # the seams across tile borders are no rougher than the source's own neighbour differences
    src_step = np.abs(np.diff(P, axis=1)).mean()
    out = ts.synthesize(P, 36 * 3, seed=2)
    seam = np.abs(out[:, 36] - out[:, 35]).mean()
    assert seam < 3 * src_step


def test_tiling_bad_input():
    with pytest.raises(InputError):
        tiling.make_tiles(np.zeros((20, 20)), 11)
    with pytest.raises(InputError):
        tiling.make_tiles(np.zeros((20, 20)), 2, tile_size=3)
    ts = tiling.make_tiles(np.random.default_rng(0).random((20, 20)), 2)
    with pytest.raises(InputError):
        ts.apply(np.zeros((10, 10)))
