"""Catmull-Rom bicubic interpolation of a gridded heightmap: height and its exact
gradient, continuous across cells (``bicubic``), on a grid padded by one cell of
linear extrapolation (``_pad_linear``, ``padded_fields``). :class:`~undulating_marl.core.terrain.HeightmapTerrain`
and the bank of fields (:mod:`undulating_marl.core.terrain_bank`) both pad here and
interpolate through the step's compiled query (``_terrain_kernels``): the weights and
the sum are written once."""

from __future__ import annotations

from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels

__all__ = ["bicubic", "padded_fields"]


def padded_fields(heights: np.ndarray, dtype: Any) -> tuple[np.ndarray, np.ndarray, int]:
    """One or K grids ((ny, nx) or (K, ny, nx)) padded by :func:`_pad_linear`, raveled into
    one flat array in ``dtype``; the 16 flat offsets of a cell's samples; the stride
    between two grids' first samples."""
    fields = heights[None] if heights.ndim == 2 else heights
    padded = np.stack([_pad_linear(f) for f in fields]).astype(dtype)
    width = padded.shape[2]
    offsets = (np.arange(4)[:, None] * width + np.arange(4)[None, :]).reshape(16, 1)
    return padded.ravel(), offsets, padded.shape[1] * padded.shape[2]


def bicubic(flat: np.ndarray, offsets: np.ndarray, shape: tuple[int, int], origin: Any, cell_size: Any,
            x: np.ndarray, y: np.ndarray, base: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Catmull-Rom height and gradient at (x, y) (one shape, one float dtype) from a
    padded grid ``flat`` (raveled, one cell of linear extrapolation on every side, see
    ``_pad_linear``; ``padded_fields`` makes it and ``offsets``) of ``shape`` (ny, nx)
    samples. ``base`` is added to every flat index: a grid's start in a bank of grids,
    per point (``x.shape``) or one for all. The compiled grid query
    (``_terrain_kernels.terrain_at``), the step's own; its numpy statement is in
    ``tests/reference/numpy_routes.py``. ``offsets`` is kept for the signature: the
    padded grid's width fixes them."""
    del offsets  # the grid's width gives them
    shape_q = x.shape
    dt = x.dtype
    ta = _terrain_kernels.grid_arrays(np.ascontiguousarray(flat, dtype=dt), shape, origin, cell_size,
                                      np.zeros(1, dtype=np.int64), dt)
    start = np.broadcast_to(np.asarray(base, dtype=np.int64), shape_q)
    h, hx, hy = _terrain_kernels.points_at(ta, x, y, start)
    return h.reshape(shape_q), hx.reshape(shape_q), hy.reshape(shape_q)


def _pad_linear(z: np.ndarray) -> np.ndarray:
    """Pad one cell on every side by linear extrapolation (keeps border slopes)."""
    p = np.pad(z, 1, mode="edge")
    p[0, :] = 2.0 * p[1, :] - p[2, :]
    p[-1, :] = 2.0 * p[-2, :] - p[-3, :]
    p[:, 0] = 2.0 * p[:, 1] - p[:, 2]
    p[:, -1] = 2.0 * p[:, -2] - p[:, -3]
    return p
