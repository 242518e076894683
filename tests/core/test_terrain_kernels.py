"""The built-in terrain kinds' compiled queries (``core/_terrain_kernels.py``): the loop over
points (``terrain_points``, in two passes on a grid) and the heights alone
(``terrain_heights``, for the height patch) give exactly the numbers of the one-point
query ``terrain_at``, on every kind and dtype, at points inside and beyond the grid."""

from __future__ import annotations

import numpy as np
import pytest

from undulating_marl.core import _terrain_kernels as TK
from undulating_marl.core.terrain import GaussianHillsTerrain, HeightmapTerrain, SlopeTerrain
from undulating_marl.core.terrain_bank import TerrainBank


def _terrains():
    rng = np.random.default_rng(3)
    bank = TerrainBank(heights=rng.normal(0.0, 2.0, (4, 17, 21)), cell_size=2.5, origin=(-20.0, -25.0))
    return {
        "hills": GaussianHillsTerrain.random(rng, n_hills=7),
        "plane": SlopeTerrain(slope_x=0.2, slope_y=-0.1),
        "heightmap": HeightmapTerrain(rng.normal(0.0, 1.0, (23, 19)), cell_size=1.5, origin=(-10.0, -12.0)),
        "bank": bank.select([2, 0, 3]),
    }


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("kind", ["hills", "plane", "heightmap", "bank"])
def test_points_and_heights_are_the_one_point_query_exactly(kind, dtype):
    terrain = _terrains()[kind]
    nb, m = 3, 97
    ta = TK.compiled_terrain(terrain, nb, dtype)
    rng = np.random.default_rng(5)
    x = rng.uniform(-40.0, 40.0, (nb, m)).astype(dtype)  # past the grids' edges too: clamped alike
    y = rng.uniform(-40.0, 40.0, (nb, m)).astype(dtype)
    for b in range(nb):
        start = np.full(m, ta.start[b], dtype=np.int64)
        h, hx, hy, h2 = (np.empty(m, dtype=dtype) for _ in range(4))
        TK.terrain_points(ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, start, x[b], y[b], m, h, hx, hy,
                          np.empty((16, m), dtype=dtype), np.empty(m, dtype=np.int64))
        TK.terrain_heights(ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, start, x[b], y[b], m, h2,
                           np.empty((8, m), dtype=dtype), np.empty(m, dtype=np.int64))
        one = np.array([TK.terrain_at(ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, int(ta.start[b]), x[b, j],
                                      y[b, j]) for j in range(m)], dtype=dtype)
        np.testing.assert_array_equal(h, one[:, 0])
        np.testing.assert_array_equal(hx, one[:, 1])
        np.testing.assert_array_equal(hy, one[:, 2])
        np.testing.assert_array_equal(h2, h)
    want = terrain.evaluate(x, y)  # and the terrain's own answer, to rounding
    got = TK.evaluate_points(ta, x, y, dtype)
    tol = 2e-4 if dtype == np.float32 else 1e-9
    for a, w in zip(got, want, strict=True):
        np.testing.assert_allclose(a, np.broadcast_to(w, a.shape), rtol=tol, atol=tol)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_heightmaps_and_banks_answer_through_the_compiled_query_as_the_numpy_statement_does(dtype):
    """``HeightmapTerrain.evaluate``, a bank view's and ``interpolation.bicubic`` run the
    compiled grid query; the numpy Catmull-Rom of ``tests/reference`` gives the same
    numbers (to rounding), inside the grid and clamped beyond it."""
    from tests.reference.numpy_routes import bicubic_numpy
    from undulating_marl.core.terrain import bicubic

    terrains = _terrains()
    rng = np.random.default_rng(11)
    x = rng.uniform(-40.0, 40.0, (3, 50)).astype(dtype)
    y = rng.uniform(-40.0, 40.0, (3, 50)).astype(dtype)
    tol = 2e-5 if dtype == np.float32 else 1e-10
    hm = terrains["heightmap"]
    flat, offsets = hm._padded(np.dtype(dtype))
    want = bicubic_numpy(flat, offsets, hm.shape, hm.origin, hm.cell_size, x, y)
    for got in (hm.evaluate(x, y), bicubic(flat, offsets, hm.shape, hm.origin, hm.cell_size, x, y)):
        for a, w in zip(got, want, strict=True):
            assert a.shape == x.shape and a.dtype == dtype
            np.testing.assert_allclose(a, w, rtol=tol, atol=tol)
    view = terrains["bank"]
    bank = view.bank
    flat, offsets, stride = bank._padded(np.dtype(dtype))
    base = (np.asarray(view.index) * stride)[:, None] + np.zeros(x.shape, dtype=np.int64)
    want = bicubic_numpy(flat, offsets, bank.shape, bank.origin, bank.cell_size, x, y, base)
    for a, w in zip(view.evaluate(x, y), want, strict=True):
        np.testing.assert_allclose(a, w, rtol=tol, atol=tol)
    one = view.for_env(1).evaluate(x[1], y[1])
    np.testing.assert_allclose(one[0], want[0][1], rtol=tol, atol=tol)
