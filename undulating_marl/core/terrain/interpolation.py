"""Catmull-Rom bicubic interpolation of a gridded heightmap: height and its exact
gradient, continuous across cells (``bicubic``), on a grid padded by one cell of
linear extrapolation (``_pad_linear``). :class:`~undulating_marl.core.terrain.HeightmapTerrain`
and the bank of fields (:mod:`undulating_marl.core.terrain_bank`) both interpolate here."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["bicubic"]


# Catmull-Rom cubic convolution weights for the 4 samples i-1, i, i+1, i+2 at fraction t
# in [0, 1], and their derivatives. The resulting surface is C1: height and gradient are
# continuous across cells, and the gradient is the exact derivative of the height.
# Written out term by term on flat arrays: numpy's batched 4x4 matmul is several times
# slower than these elementwise operations at the sizes the simulation uses.
def _catmull_rom(t: np.ndarray) -> tuple[tuple[np.ndarray, ...], tuple[np.ndarray, ...]]:
    t2 = t * t
    t3 = t2 * t
    w = (
        0.5 * (-t3 + 2.0 * t2 - t),
        1.5 * t3 - 2.5 * t2 + 1.0,
        0.5 * (-3.0 * t3 + 4.0 * t2 + t),
        0.5 * (t3 - t2),
    )
    dw = (
        -1.5 * t2 + 2.0 * t - 0.5,
        4.5 * t2 - 5.0 * t,
        -4.5 * t2 + 4.0 * t + 0.5,
        1.5 * t2 - t,
    )
    return w, dw


def bicubic(flat: np.ndarray, offsets: np.ndarray, shape: tuple[int, int], origin: Any, cell_size: Any,
            x: np.ndarray, y: np.ndarray, base: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Catmull-Rom height and gradient at (x, y) (one shape, one float dtype) from a
    padded grid ``flat`` (raveled, one cell of linear extrapolation on every side, see
    ``_pad_linear``) of ``shape`` (ny, nx) samples, with ``offsets`` the 16 flat
    offsets of a cell's samples. ``base`` is added to every flat index: a grid's start
    in a bank of grids, per point (``x.shape``) or one for all."""
    shape_q = x.shape
    dt = x.dtype
    ny, nx = shape
    # Grid coordinates in cells; stay in the query dtype (no float64 upcast).
    u = (x.ravel() - dt.type(origin[0])) * dt.type(1.0 / cell_size[0])
    w = (y.ravel() - dt.type(origin[1])) * dt.type(1.0 / cell_size[1])
    u = np.clip(u, dt.type(0.0), dt.type(nx - 1))
    w = np.clip(w, dt.type(0.0), dt.type(ny - 1))
    iu = np.minimum(u.astype(np.intp), nx - 2)
    iw = np.minimum(w.astype(np.intp), ny - 2)
    tu = u - iu.astype(dt)
    tw = w - iw.astype(dt)
    # p[4 * row + col]: the 4x4 samples around each point, row along y (padded grid
    # index iw + row, iu + col is sample iw - 1 + row, iu - 1 + col).
    start = iw * (nx + 2) + iu
    if not isinstance(base, int) or base:
        start = start + (np.ravel(base) if np.ndim(base) else base)
    p = flat.take(offsets + start[None, :])
    (a0, a1, a2, a3), (b0, b1, b2, b3) = _catmull_rom(tu)
    (c0, c1, c2, c3), (d0, d1, d2, d3) = _catmull_rom(tw)
    rows = [a0 * p[4 * j] + a1 * p[4 * j + 1] + a2 * p[4 * j + 2] + a3 * p[4 * j + 3] for j in range(4)]
    drows = [b0 * p[4 * j] + b1 * p[4 * j + 1] + b2 * p[4 * j + 2] + b3 * p[4 * j + 3] for j in range(4)]
    h = c0 * rows[0] + c1 * rows[1] + c2 * rows[2] + c3 * rows[3]
    hx = (c0 * drows[0] + c1 * drows[1] + c2 * drows[2] + c3 * drows[3]) * dt.type(1.0 / cell_size[0])
    hy = (d0 * rows[0] + d1 * rows[1] + d2 * rows[2] + d3 * rows[3]) * dt.type(1.0 / cell_size[1])
    return h.reshape(shape_q), hx.reshape(shape_q), hy.reshape(shape_q)


def _pad_linear(z: np.ndarray) -> np.ndarray:
    """Pad one cell on every side by linear extrapolation (keeps border slopes)."""
    p = np.pad(z, 1, mode="edge")
    p[0, :] = 2.0 * p[1, :] - p[2, :]
    p[-1, :] = 2.0 * p[-2, :] - p[-3, :]
    p[:, 0] = 2.0 * p[:, 1] - p[:, 2]
    p[:, -1] = 2.0 * p[:, -2] - p[:, -3]
    return p
