"""The built-in terrain kinds as compiled point queries, for the fused step.

:func:`compiled_terrain` turns a terrain into a :class:`TerrainArrays` when its class has a
compiled form (flat, plane, Gaussian hills, heightmap, procedural, a bank of fields: each
kind's ``compiled_form`` method, beside its ``evaluate``, builds it with
:func:`hills_arrays`, :func:`constant_arrays` or :func:`grid_arrays`) and returns None
otherwise: the step then queries the terrain's own ``evaluate`` between
compiled stages, so any Python :class:`~undulating_marl.core.terrain.Terrain` plugs in, at
the cost of leaving the kernels twice per sub-step. :func:`terrain_at` answers one point
(height and gradient, float64) of environment ``b``; the step, the height patch and
``GaussianHillsTerrain.evaluate`` call it.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from undulating_marl.core._fastmath import fexp
from undulating_marl.core._kernels import CHUNK, _jit, _jit_parallel, _numba, _parallel, _pick, _twin

__all__ = ["TerrainArrays", "compiled_terrain", "hills_arrays", "constant_arrays", "grid_arrays", "terrain_at",
           "terrain_points", "terrain_heights", "evaluate_points", "points_at"]

HILLS, PLANE, GRID = 0, 1, 2


class TerrainArrays(NamedTuple):
    """A compiled terrain, every number in the state's dtype: ``code`` (HILLS, PLANE or
    GRID); ``hp`` (5, K) hills' centre x, centre y, height, -1 / (2 s^2) and -1 / s^2, or
    (plane) slopes in ``hp[0:2, 0]``; ``base`` the constant height; ``flat`` padded grid
    samples (every field of a bank); ``gi`` (nx, ny, padded row width); ``gf`` the grid's
    origin, inverse cell sizes, ``nx - 1``, ``ny - 1``, ``nx - 2``, ``ny - 2`` and the
    interpolation's constants (see ``_GF``); ``start`` (B,) each environment's first
    sample in ``flat``."""

    code: int
    hp: np.ndarray
    base: Any
    flat: np.ndarray
    gi: np.ndarray
    gf: np.ndarray
    start: np.ndarray


# gf entries: OX, OY, ICX, ICY, NX1, NY1, NX2, NY2, then the constants
_GF_CONSTS = (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 4.5, 5.0)
C0, C05, C1, C15, C2, C25, C3, C4, C45, C5 = range(8, 18)


def hills_arrays(terrain: Any, batch: int, dt: np.dtype) -> TerrainArrays:
    """The compiled form of Gaussian hills (``centers``, ``heights``, ``widths``, ``base``),
    cached on the terrain per dtype."""
    cache = terrain.__dict__.setdefault("_cast", {})
    key = ("compiled", dt.str)
    if key not in cache:
        inv2s2 = 0.5 / terrain.widths ** 2
        cache[key] = np.ascontiguousarray(np.stack([terrain.centers[:, 0], terrain.centers[:, 1], terrain.heights,
                                                    -inv2s2, -2.0 * inv2s2]).astype(dt))
    return TerrainArrays(HILLS, cache[key], dt.type(terrain.base), *_no_grid(dt), np.zeros(batch, dtype=np.int64))


def constant_arrays(height: float, slope_x: float, slope_y: float, batch: int, dt: np.dtype) -> TerrainArrays:
    """The compiled form of a plane ``height + slope_x x + slope_y y`` (flat: slopes 0)."""
    if slope_x == 0.0 and slope_y == 0.0:
        return TerrainArrays(HILLS, np.zeros((5, 0), dtype=dt), dt.type(height), *_no_grid(dt),
                             np.zeros(batch, dtype=np.int64))
    hp = np.zeros((5, 1), dtype=dt)
    hp[0, 0], hp[1, 0] = slope_x, slope_y
    return TerrainArrays(PLANE, hp, dt.type(height), *_no_grid(dt), np.zeros(batch, dtype=np.int64))


def grid_arrays(padded: np.ndarray, shape: tuple[int, int], origin: Any, cell: Any, start: np.ndarray,
                dt: np.dtype) -> TerrainArrays:
    """The compiled form of padded Catmull-Rom grids (``interpolation._pad_linear``, raveled,
    in ``dt``) of ``shape`` (ny, nx) samples; ``start`` (B,) each environment's first sample."""
    ny, nx = shape
    gi = np.array([nx, ny, nx + 2], dtype=np.int64)
    gf = np.array([origin[0], origin[1], 1.0 / cell[0], 1.0 / cell[1], nx - 1, ny - 1, nx - 2, ny - 2,
                   *_GF_CONSTS], dtype=dt)
    return TerrainArrays(GRID, np.zeros((5, 0), dtype=dt), dt.type(0.0), padded, gi, gf,
                         np.asarray(start, dtype=np.int64))


def _no_grid(dt: np.dtype) -> tuple[np.ndarray, ...]:
    return np.zeros(1, dtype=dt), np.zeros(3, dtype=np.int64), np.zeros(8 + len(_GF_CONSTS), dtype=dt)


def compiled_terrain(terrain: Any, batch: int, dtype: Any = np.float32) -> TerrainArrays | None:
    """``terrain``'s compiled form, in ``dtype``, for a batch of ``batch`` environments: what
    its class's own ``compiled_form(batch, dtype)`` returns (the built-in kinds define one
    beside their ``evaluate``), or None where its class defines none, a subclass included
    (it may answer otherwise): then the step calls its ``evaluate``."""
    form = type(terrain).__dict__.get("compiled_form")
    if form is None:
        return None
    dt = np.dtype(dtype)
    key = (id(terrain), batch, dt.char)
    got = _FORMS.get(key)
    if got is None or got[0] is not terrain:  # a terrain's compiled form is made once per batch and dtype
        if len(_FORMS) > 64:
            _FORMS.clear()
        got = _FORMS[key] = (terrain, form(terrain, batch, dt))
    return got[1]  # type: ignore[no-any-return]


#: (id(terrain), batch, dtype) -> (terrain, its compiled form): terrains do not change
#: once built (a new field is a new terrain, or a new view of a bank).
_FORMS: dict[tuple[int, int, str], tuple[Any, Any]] = {}


@_jit
def _height_weights(t: Any, gf: Any) -> tuple[Any, Any, Any, Any]:  # pragma: no cover
    """Catmull-Rom weights of the four samples at fraction ``t``."""
    t2 = t * t
    t3 = t2 * t
    return (gf[C05] * (-t3 + gf[C2] * t2 - t), gf[C15] * t3 - gf[C25] * t2 + gf[C1],
            gf[C05] * (-gf[C3] * t3 + gf[C4] * t2 + t), gf[C05] * (t3 - t2))


@_jit
def _weights(t: Any, gf: Any) -> tuple[Any, Any, Any, Any, Any, Any, Any, Any]:  # pragma: no cover
    """Catmull-Rom weights of the four samples at fraction ``t`` and of their derivative."""
    a0, a1, a2, a3 = _height_weights(t, gf)
    t2 = t * t
    return (a0, a1, a2, a3, -gf[C15] * t2 + gf[C2] * t - gf[C05], gf[C45] * t2 - gf[C5] * t,
            -gf[C45] * t2 + gf[C4] * t + gf[C05], gf[C15] * t2 - t)


@_jit
def _local(gf: Any) -> tuple[Any, ...]:  # pragma: no cover
    """``gf``'s entries as a tuple of scalars: a loop that reads its constants from a tuple
    keeps them in registers, where one that reads them from an array reloads them on every
    iteration (the compiler cannot tell that the loop's stores leave ``gf`` alone), which
    kept the loops over points from vectorising (the height patch ran 2x slower)."""
    return (gf[0], gf[1], gf[2], gf[3], gf[4], gf[5], gf[6], gf[7], gf[8], gf[9], gf[10], gf[11], gf[12],
            gf[13], gf[14], gf[15], gf[16], gf[17])


@_jit
def _cell(gi: Any, gf: Any, start: int, x: Any, y: Any) -> tuple[int, Any, Any]:  # pragma: no cover
    """The first of the 4 x 4 samples around (x, y) in ``flat`` (the query clamped to the
    padded grid) and the fractions (u, v) within its cell."""
    u = min(max((x - gf[0]) * gf[2], gf[C0]), gf[4])
    v = min(max((y - gf[1]) * gf[3], gf[C0]), gf[5])
    fu = min(np.floor(u), gf[6])
    fv = min(np.floor(v), gf[7])
    return start + int(fv) * gi[2] + int(fu), u - fu, v - fv


@_jit
def terrain_at(code: int, hp: Any, base: Any, flat: Any, gi: Any, gf: Any, start: int, x: Any,
               y: Any) -> tuple[Any, Any, Any]:  # pragma: no cover
    """Height and gradient at (x, y) of a compiled terrain, in its dtype; ``start`` is the
    environment's first sample in ``flat`` (grids only)."""
    if code == HILLS:
        h = base - base
        hx = h
        hy = h
        for k in range(hp.shape[1]):
            dx = x - hp[0, k]
            dy = y - hp[1, k]
            g = hp[2, k] * fexp((dx * dx + dy * dy) * hp[3, k])
            h += g
            g *= hp[4, k]
            hx += g * dx
            hy += g * dy
        return h + base, hx, hy
    if code == PLANE:
        return base + hp[0, 0] * x + hp[1, 0] * y, hp[0, 0], hp[1, 0]
    # GRID: Catmull-Rom (cubic convolution) on the padded grid, queries clamped to it
    w = gi[2]
    r, tu, tv = _cell(gi, gf, start, x, y)
    a0, a1, a2, a3, b0, b1, b2, b3 = _weights(tu, gf)
    c0, c1, c2, c3, d0, d1, d2, d3 = _weights(tv, gf)
    h = gf[C0]
    hx = gf[C0]
    hy = gf[C0]
    for j in range(4):
        p0 = flat[r]
        p1 = flat[r + 1]
        p2 = flat[r + 2]
        p3 = flat[r + 3]
        row = a0 * p0 + a1 * p1 + a2 * p2 + a3 * p3
        drow = b0 * p0 + b1 * p1 + b2 * p2 + b3 * p3
        cj = c0 if j == 0 else c1 if j == 1 else c2 if j == 2 else c3
        dj = d0 if j == 0 else d1 if j == 1 else d2 if j == 2 else d3
        h += cj * row
        hx += cj * drow
        hy += dj * row
        r += w
    return h, hx * gf[2], hy * gf[3]


@_jit
def terrain_points(code: int, hp: Any, base: Any, flat: Any, gi: Any, gf: Any, start: Any, x: Any, y: Any,
                   m: int, h: Any, hx: Any, hy: Any, wt: Any, at: Any) -> None:  # pragma: no cover
    """:func:`terrain_at` at the first ``m`` points of x, y (``start`` per point), into h,
    hx, hy. Hills go hill by hill over all points, so that the loop over points vectorises;
    each point sums its hills in hill order, as :func:`terrain_at` does. ``wt`` (16, >= m)
    and ``at`` (>= m, int64) are the caller's scratch (a grid's weights and cells: an
    allocation per call cost more than the query in a parallel loop)."""
    if code == HILLS:
        zero = base - base
        for j in range(m):
            h[j] = zero
            hx[j] = zero
            hy[j] = zero
        for k in range(hp.shape[1]):
            cx = hp[0, k]
            cy = hp[1, k]
            amp = hp[2, k]
            ni = hp[3, k]
            km = hp[4, k]
            for j in range(m):
                dx = x[j] - cx
                dy = y[j] - cy
                g = amp * fexp((dx * dx + dy * dy) * ni)
                h[j] += g
                g *= km
                hx[j] += g * dx
                hy[j] += g * dy
        for j in range(m):
            h[j] += base
        return
    if code == PLANE:
        for j in range(m):
            h[j], hx[j], hy[j] = terrain_at(code, hp, base, flat, gi, gf, start[j], x[j], y[j])
        return
    # GRID in two passes: every point's cell and weights (a loop that vectorises), then the
    # 4 x 4 samples of each; the same operations in the same order as terrain_at
    g = _local(gf)
    for j in range(m):
        at[j], tu, tv = _cell(gi, g, start[j], x[j], y[j])
        wt[0, j], wt[1, j], wt[2, j], wt[3, j], wt[4, j], wt[5, j], wt[6, j], wt[7, j] = _weights(tu, g)
        wt[8, j], wt[9, j], wt[10, j], wt[11, j], wt[12, j], wt[13, j], wt[14, j], wt[15, j] = _weights(tv, g)
    w = gi[2]
    for j in range(m):
        r = at[j]
        a = g[C0]
        ax = g[C0]
        ay = g[C0]
        for i in range(4):
            p0 = flat[r]
            p1 = flat[r + 1]
            p2 = flat[r + 2]
            p3 = flat[r + 3]
            row = wt[0, j] * p0 + wt[1, j] * p1 + wt[2, j] * p2 + wt[3, j] * p3
            drow = wt[4, j] * p0 + wt[5, j] * p1 + wt[6, j] * p2 + wt[7, j] * p3
            a += wt[8 + i, j] * row
            ax += wt[8 + i, j] * drow
            ay += wt[12 + i, j] * row
            r += w
        h[j] = a
        hx[j] = ax * g[2]
        hy[j] = ay * g[3]


@_jit
def terrain_heights(code: int, hp: Any, base: Any, flat: Any, gi: Any, gf: Any, start: Any, x: Any, y: Any,
                    m: int, h: Any, wt: Any, at: Any) -> None:  # pragma: no cover
    """The heights of :func:`terrain_points` alone (the same numbers), into h: the height
    patch needs no gradient, and skipping it halves a grid's work. ``wt`` (8, >= m) and
    ``at`` as in :func:`terrain_points`."""
    if code == HILLS:
        zero = base - base
        for j in range(m):
            h[j] = zero
        for k in range(hp.shape[1]):
            cx = hp[0, k]
            cy = hp[1, k]
            amp = hp[2, k]
            ni = hp[3, k]
            for j in range(m):
                dx = x[j] - cx
                dy = y[j] - cy
                h[j] += amp * fexp((dx * dx + dy * dy) * ni)
        for j in range(m):
            h[j] += base
        return
    if code == PLANE:
        for j in range(m):
            h[j] = base + hp[0, 0] * x[j] + hp[1, 0] * y[j]
        return
    g = _local(gf)
    for j in range(m):
        at[j], tu, tv = _cell(gi, g, start[j], x[j], y[j])
        wt[0, j], wt[1, j], wt[2, j], wt[3, j] = _height_weights(tu, g)
        wt[4, j], wt[5, j], wt[6, j], wt[7, j] = _height_weights(tv, g)
    w = gi[2]
    for j in range(m):
        r = at[j]
        a = g[C0]
        for i in range(4):
            a += wt[4 + i, j] * (wt[0, j] * flat[r] + wt[1, j] * flat[r + 1] + wt[2, j] * flat[r + 2]
                                 + wt[3, j] * flat[r + 3])
            r += w
        h[j] = a


def _points(code: int, hp: Any, base: float, flat: Any, gi: Any, gf: Any, start: Any, x: Any, y: Any,
            h: Any, hx: Any, hy: Any) -> None:  # pragma: no cover
    """``terrain_at`` over (B, m) points, row b of environment b."""
    nb, m = x.shape
    for b in _numba.prange(nb):
        terrain_points(code, hp, base, flat, gi, gf, np.full(m, start[b]), x[b], y[b], m, h[b], hx[b], hy[b],
                       np.empty((16, m), dtype=h.dtype), np.empty(m, dtype=np.int64))


_points_serial = _jit(_points)
_points_parallel = _jit_parallel(_points)


def _points_flat(code: int, hp: Any, base: Any, flat: Any, gi: Any, gf: Any, start: Any, x: Any, y: Any, h: Any,
                 hx: Any, hy: Any) -> None:  # pragma: no cover
    """``terrain_points`` over flat points, each with its own first sample ``start``."""
    total = x.size
    for c in _numba.prange((total + CHUNK - 1) // CHUNK):
        lo = c * CHUNK
        m = min(total, lo + CHUNK) - lo
        terrain_points(code, hp, base, flat, gi, gf, start[lo:lo + m], x[lo:lo + m], y[lo:lo + m], m, h[lo:lo + m],
                       hx[lo:lo + m], hy[lo:lo + m], np.empty((16, CHUNK), dtype=h.dtype),
                       np.empty(CHUNK, dtype=np.int64))


_POINTS_FLAT = _twin(_points_flat)


def points_at(ta: TerrainArrays, x: np.ndarray, y: np.ndarray, start: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, hx, hy) of a compiled terrain at flat points (x, y) in its dtype, point j in the
    grid that starts at ``start[j]`` (grids; ignored otherwise): the one route of every
    query outside the step (``HeightmapTerrain.evaluate``, banks, ``interpolation.bicubic``)."""
    dt = ta.gf.dtype
    start = np.ascontiguousarray(np.broadcast_to(start, np.shape(x)), dtype=np.int64).reshape(-1)
    x = np.ascontiguousarray(x, dtype=dt).reshape(-1)
    y = np.ascontiguousarray(y, dtype=dt).reshape(-1)
    h, hx, hy = (np.empty(x.size, dtype=dt) for _ in range(3))
    _pick(_POINTS_FLAT, x.size // 16)(ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, start, x, y, h, hx, hy)
    return h, hx, hy


def evaluate_points(ta: TerrainArrays, x: np.ndarray, y: np.ndarray, dtype: Any
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(h, hx, hy) in ``dtype`` (that of ``ta``) at points (B, m) (row b in environment b's field)."""
    h, hx, hy = (np.empty(x.shape, dtype=dtype) for _ in range(3))
    run = _points_parallel if _parallel(x.shape[0]) and x.size >= 4096 else _points_serial
    run(ta.code, ta.hp, ta.base, ta.flat, ta.gi, ta.gf, ta.start, x, y, h, hx, hy)
    return h, hx, hy
