"""Terrain: smooth height fields h(x, y) with their gradients, batched over any shape.

Every terrain answers, for arrays of horizontal points ``x`` and ``y`` of any (equal)
shape, the height ``h``, the gradient ``(h_x, h_y)`` and the unit normal
``n = normalize(-h_x, -h_y, 1)``. All kinds are frozen dataclasses that validate their
parameters and pickle. Results keep the floating dtype of the query (float32 in,
float32 out), so a float32 simulation never silently upcasts.

Kinds
-----
========================  ===========================================================
``FlatTerrain``           constant height
``SlopeTerrain``          a plane, h = h0 + s_x x + s_y y
``GaussianHillsTerrain``  sum of Gaussian hills (closed-form gradient)
``SinusoidalTerrain``     h = A sin(2 pi x / l_x + p_x) cos(2 pi y / l_y + p_y)
``HeightmapTerrain``      any 2-D grid (e.g. a DEM), Catmull-Rom bicubic interpolation
                          whose gradient is continuous and is the exact derivative
``ProceduralTerrain``     a seeded random field (spectral synthesis) on a heightmap
``TerracesTerrain``       flat benches joined by smooth risers (closed-form gradient)
========================  ===========================================================

A new kind is one class here: subclass :class:`Terrain` as a frozen dataclass that
validates its fields, implement ``bounds`` and ``evaluate`` (and ``shifted`` for an
exact move, else the float64 wrapper is used), and add it to :data:`TERRAIN_KINDS`.

Bounds: every terrain has a rectangle ``bounds``; what a robot does at its border is
decided by the simulation config (``SimConfig.boundary``), not by the terrain. Analytic
kinds can be evaluated anywhere; a heightmap clamps queries outside its rectangle to
the nearest border point.

Units are metres; gradients are dimensionless (metres per metre).
"""

from __future__ import annotations

import abc
import dataclasses
import os
import zipfile
from collections.abc import Mapping
from typing import Any

import numpy as np

from undulating_marl.core import _step_kernels
from undulating_marl.core._validation import (
    MAX_ABS,
    MAX_HEIGHT,
    MAX_RESOLUTION,
    MIN_POSITIVE,
    check_array,
    check_int,
    check_positive,
    check_range,
    check_real,
    from_mapping,
    set_field,
)

__all__ = [
    "Bounds",
    "Terrain",
    "FlatTerrain",
    "SlopeTerrain",
    "GaussianHillsTerrain",
    "SinusoidalTerrain",
    "HeightmapTerrain",
    "ProceduralTerrain",
    "TerracesTerrain",
    "ShiftedTerrain",
    "local_frame",
    "bicubic",
    "TERRAIN_KINDS",
    "make_terrain",
]


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Axis-aligned rectangle [xmin, xmax] x [ymin, ymax] in metres."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    def __post_init__(self) -> None:
        for name in ("xmin", "xmax", "ymin", "ymax"):
            set_field(self, name, check_real("Bounds", name, getattr(self, name)))
        if not self.xmax > self.xmin:
            raise ValueError(f"Bounds.xmax ({self.xmax}) must be > xmin ({self.xmin})")
        if not self.ymax > self.ymin:
            raise ValueError(f"Bounds.ymax ({self.ymax}) must be > ymin ({self.ymin})")

    @property
    def size(self) -> tuple[float, float]:
        """Width and height of the rectangle (m)."""
        return self.xmax - self.xmin, self.ymax - self.ymin

    @property
    def center(self) -> tuple[float, float]:
        return 0.5 * (self.xmin + self.xmax), 0.5 * (self.ymin + self.ymax)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of points inside (border included)."""
        return (x >= self.xmin) & (x <= self.xmax) & (y >= self.ymin) & (y <= self.ymax)

    def clip(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest points inside the rectangle."""
        return (np.minimum(np.maximum(x, self.xmin), self.xmax),
                np.minimum(np.maximum(y, self.ymin), self.ymax))


def _as_bounds(value: Any) -> Bounds:
    if isinstance(value, Bounds):
        return value
    try:
        xmin, xmax, ymin, ymax = value
    except (TypeError, ValueError) as exc:
        raise ValueError(
            f"bounds must be a Bounds or (xmin, xmax, ymin, ymax), got {value!r}"
        ) from exc
    return Bounds(xmin, xmax, ymin, ymax)


DEFAULT_BOUNDS = Bounds(-100.0, 100.0, -100.0, 100.0)


def _check_height_range(owner: str, low: float, high: float) -> None:
    """Every kind's heights over its bounds lie within ±MAX_HEIGHT (as a heightmap's must)."""
    worst = max(abs(low), abs(high))
    if not np.isfinite(worst) or worst > MAX_HEIGHT:
        raise ValueError(f"{owner}: heights over its bounds reach {worst:.6g} m, beyond the ±{MAX_HEIGHT:g} m "
                         "that every terrain is held to")


def _corners(b: Bounds) -> tuple[np.ndarray, np.ndarray]:
    return np.array([b.xmin, b.xmax, b.xmin, b.xmax]), np.array([b.ymin, b.ymin, b.ymax, b.ymax])


def _float_dtype(*arrays: np.ndarray) -> np.dtype:
    dt = np.result_type(*arrays)
    return dt if np.issubdtype(dt, np.floating) else np.dtype(np.float64)


class Terrain(abc.ABC):
    """Base class of all terrains: implement ``bounds`` and ``evaluate``.

    A user terrain subclasses this, defines ``bounds`` (a :class:`Bounds`) and
    ``evaluate(x, y) -> (h, h_x, h_y)``; everything else (``height``, ``gradient``,
    ``normal``) follows. ``undulating_marl.tools.checks`` verifies a user terrain's gradient
    against finite differences.
    """

    bounds: Bounds

    @abc.abstractmethod
    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Height and gradient at points (x, y): three arrays of the points' shape."""

    def height(self, x: Any, y: Any) -> np.ndarray:
        """Height h(x, y) in metres."""
        return self.evaluate(x, y)[0]

    def gradient(self, x: Any, y: Any) -> np.ndarray:
        """Gradient (h_x, h_y), stacked on a last axis of size 2."""
        _, hx, hy = self.evaluate(x, y)
        return np.stack([hx, hy], axis=-1)

    def normal(self, x: Any, y: Any) -> np.ndarray:
        """Unit surface normal normalize(-h_x, -h_y, 1), last axis of size 3."""
        _, hx, hy = self.evaluate(x, y)
        inv = 1.0 / np.sqrt(1.0 + hx * hx + hy * hy)
        return np.stack([-hx * inv, -hy * inv, inv], axis=-1)

    def for_env(self, b: int) -> Terrain:
        """The terrain of environment ``b`` of a batch: this one (a bank's view answers
        the field of that environment, see :mod:`undulating_marl.core.terrain_bank`)."""
        return self

    def for_envs(self, start: int, stop: int) -> Terrain:
        """The terrain of environments ``start`` to ``stop - 1`` of a batch, for queries
        whose leading axis runs over those environments only: this one. A terrain whose
        field differs by environment (a bank's view, see
        :mod:`undulating_marl.core.terrain_bank`) overrides this with the view of that
        range, as it overrides :meth:`for_env`. A terrain that overrides only
        :meth:`for_env` raises NotImplementedError here, and code that splits a batch
        into parts (the ``safe`` controller's threads) then leaves the batch whole."""
        if type(self).for_env is not Terrain.for_env:
            raise NotImplementedError(f"{type(self).__name__} overrides for_env but not for_envs: "
                                      "its field may differ by environment")
        return self

    def shifted(self, dx: float, dy: float) -> Terrain:
        """The same ground in a frame moved by (dx, dy): ``t.shifted(dx, dy)`` at (x, y)
        is ``t`` at (x + dx, y + dy). The env simulates in the frame centred on the
        map (see :func:`~undulating_marl.core.terrain.local_frame`), so that float32 positions keep millimetre
        precision wherever the map lies (a DEM in UTM metres sits near (5e5, 4.5e6)).
        Kinds override this with an exact copy of themselves; the default wraps the
        terrain and evaluates it in float64."""
        if dx == 0.0 and dy == 0.0:
            return self
        return ShiftedTerrain(self, (dx, dy))

    def sample_grid(self, nx: int, ny: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Heights on a regular nx-by-ny grid over the bounds: (xs, ys, H[ny, nx])."""
        b = self.bounds
        xs = np.linspace(b.xmin, b.xmax, nx)
        ys = np.linspace(b.ymin, b.ymax, ny)
        gx, gy = np.meshgrid(xs, ys)
        return xs, ys, self.height(gx, gy)


def _shift_bounds(b: Bounds, dx: float, dy: float) -> Bounds:
    return Bounds(b.xmin - dx, b.xmax - dx, b.ymin - dy, b.ymax - dy)


def local_frame(terrain: Terrain) -> tuple[Terrain, tuple[float, float]]:
    """``(local, origin)``: the terrain moved so that its bounds are centred on (0, 0),
    and the map point (float64) that became the local (0, 0). A centred terrain comes
    back unchanged with origin (0, 0)."""
    cx, cy = terrain.bounds.center
    return terrain.shifted(cx, cy), (float(cx), float(cy))


def _prepare(x: Any, y: Any) -> tuple[np.ndarray, np.ndarray]:
    x = np.asarray(x)
    y = np.asarray(y)
    if x.shape != y.shape:
        raise ValueError(f"terrain query x and y must have one shape, got {x.shape} and {y.shape}")
    dt = _float_dtype(x, y)
    return x.astype(dt, copy=False), y.astype(dt, copy=False)


@dataclasses.dataclass(frozen=True)
class FlatTerrain(Terrain):
    """Flat ground at a constant height ``height0`` (m)."""

    height0: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        set_field(self, "height0", check_real("FlatTerrain", "height0", self.height0))
        set_field(self, "bounds", _as_bounds(self.bounds))
        _check_height_range("FlatTerrain", self.height0, self.height0)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        zero = np.zeros_like(x)
        return zero + self.height0, zero, zero.copy()

    def shifted(self, dx: float, dy: float) -> Terrain:
        return dataclasses.replace(self, bounds=_shift_bounds(self.bounds, dx, dy))


@dataclasses.dataclass(frozen=True)
class SlopeTerrain(Terrain):
    """A plane h = height0 + slope_x * x + slope_y * y (slopes in m/m).

    A slope of angle ``a`` along x is ``slope_x = tan(a)``.
    """

    slope_x: float = 0.2
    slope_y: float = 0.0
    height0: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        for name in ("slope_x", "slope_y", "height0"):
            set_field(self, name, check_real("SlopeTerrain", name, getattr(self, name)))
        set_field(self, "bounds", _as_bounds(self.bounds))
        cx, cy = _corners(self.bounds)
        h = self.height0 + self.slope_x * cx + self.slope_y * cy
        _check_height_range("SlopeTerrain", float(h.min()), float(h.max()))

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        h = self.height0 + self.slope_x * x + self.slope_y * y
        return h, np.full_like(x, self.slope_x), np.full_like(x, self.slope_y)

    def shifted(self, dx: float, dy: float) -> Terrain:
        return dataclasses.replace(self, height0=self.height0 + self.slope_x * dx + self.slope_y * dy,
                                   bounds=_shift_bounds(self.bounds, dx, dy))


@dataclasses.dataclass(frozen=True, eq=False)
class GaussianHillsTerrain(Terrain):
    """Sum of Gaussian hills: ``h = base + sum_k a_k exp(-|p - c_k|^2 / (2 s_k^2))``.

    ``centers`` is (K, 2) in metres, ``heights`` (K,) in metres (negative for a
    hollow), ``widths`` (K,) the standard deviations s_k in metres. Use
    :meth:`random` for a seeded draw.
    """

    centers: Any = ((30.0, 20.0), (-40.0, -10.0), (10.0, -50.0))
    heights: Any = (8.0, 6.0, -5.0)
    widths: Any = (25.0, 20.0, 18.0)
    base: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        c = check_array("GaussianHillsTerrain", "centers", self.centers, ndim=2)
        if c.shape[1] != 2:
            raise ValueError(f"GaussianHillsTerrain.centers must be (K, 2), got {c.shape}")
        k = c.shape[0]
        h = check_array("GaussianHillsTerrain", "heights", self.heights, shape=(k,))
        w = check_array("GaussianHillsTerrain", "widths", self.widths, shape=(k,))
        if np.any(w < MIN_POSITIVE):
            raise ValueError(f"GaussianHillsTerrain.widths must all be >= {MIN_POSITIVE:g} m, got {w}")
        set_field(self, "centers", c)
        set_field(self, "heights", h)
        set_field(self, "widths", w)
        set_field(self, "base", check_real("GaussianHillsTerrain", "base", self.base))
        set_field(self, "bounds", _as_bounds(self.bounds))
        _check_height_range("GaussianHillsTerrain", self.base + float(np.minimum(h, 0).sum()),
                            self.base + float(np.maximum(h, 0).sum()))

    @classmethod
    def random(
        cls,
        seed: int,
        n_hills: int = 12,
        bounds: Any = DEFAULT_BOUNDS,
        height_range: tuple[float, float] = (-6.0, 10.0),
        width_range: tuple[float, float] = (12.0, 30.0),
    ) -> GaussianHillsTerrain:
        """Seeded random hills inside ``bounds`` (reproducible from ``seed``)."""
        check_int("GaussianHillsTerrain.random", "n_hills", n_hills, minimum=1, maximum=10_000)
        for name, pair in (("height_range", height_range), ("width_range", width_range)):
            arr = check_array("GaussianHillsTerrain.random", name, pair, shape=(2,))
            if arr[1] < arr[0]:
                raise ValueError(f"GaussianHillsTerrain.random.{name} must be (low, high), got {pair!r}")
        if width_range[0] < MIN_POSITIVE:
            raise ValueError(f"GaussianHillsTerrain.random.width_range must be >= {MIN_POSITIVE:g} m, "
                             f"got {width_range!r}")
        b = _as_bounds(bounds)
        rng = np.random.default_rng(seed)
        centers = np.column_stack(
            [rng.uniform(b.xmin, b.xmax, n_hills), rng.uniform(b.ymin, b.ymax, n_hills)]
        )
        heights = rng.uniform(height_range[0], height_range[1], n_hills)
        widths = rng.uniform(width_range[0], width_range[1], n_hills)
        return cls(centers=centers, heights=heights, widths=widths, bounds=b)

    def shifted(self, dx: float, dy: float) -> Terrain:
        if dx == 0.0 and dy == 0.0:
            return self
        return GaussianHillsTerrain(centers=self.centers - np.array([dx, dy]), heights=self.heights,
                                    widths=self.widths, base=self.base,
                                    bounds=_shift_bounds(self.bounds, dx, dy))

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not (type(x) is np.ndarray and type(y) is np.ndarray and x.dtype == y.dtype
                and x.dtype.kind == "f" and x.shape == y.shape):  # else what _prepare does
            x, y = _prepare(x, y)
        shape = x.shape
        # g_i = a_i exp(-r_i^2 / (2 s_i^2)); d g_i / dx = g_i k_i dx_i, summed in hill order
        # (compiled, see _terrain_kernels.terrain_at; reference in tests/reference).
        h, hx, hy = _step_kernels.hills_evaluate(np.ascontiguousarray(x.reshape(-1)),
                                                 np.ascontiguousarray(y.reshape(-1)), self)
        return h.reshape(shape), hx.reshape(shape), hy.reshape(shape)


@dataclasses.dataclass(frozen=True)
class SinusoidalTerrain(Terrain):
    """h = amplitude * sin(2 pi x / wavelength_x + phase_x) * cos(2 pi y / wavelength_y + phase_y).

    An egg-crate of hills and hollows; amplitude and wavelengths in metres, phases in
    radians.
    """

    amplitude: float = 4.0
    wavelength_x: float = 80.0
    wavelength_y: float = 100.0
    phase_x: float = 0.0
    phase_y: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        set_field(self, "amplitude", check_real("SinusoidalTerrain", "amplitude", self.amplitude))
        for name in ("wavelength_x", "wavelength_y"):
            set_field(self, name, check_positive("SinusoidalTerrain", name, getattr(self, name)))
        for name in ("phase_x", "phase_y"):
            set_field(self, name, check_real("SinusoidalTerrain", name, getattr(self, name)))
        set_field(self, "bounds", _as_bounds(self.bounds))
        _check_height_range("SinusoidalTerrain", -abs(self.amplitude), abs(self.amplitude))

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        kx = 2.0 * np.pi / self.wavelength_x
        ky = 2.0 * np.pi / self.wavelength_y
        ax = kx * x + self.phase_x
        ay = ky * y + self.phase_y
        sx, cx = np.sin(ax), np.cos(ax)
        sy, cy = np.sin(ay), np.cos(ay)
        a = self.amplitude
        return a * sx * cy, (a * kx) * cx * cy, (-a * ky) * sx * sy

    def shifted(self, dx: float, dy: float) -> Terrain:
        two_pi = 2.0 * np.pi  # phases kept in [0, 2 pi): a float32 query adds them exactly enough
        return dataclasses.replace(
            self, phase_x=float((self.phase_x + two_pi * dx / self.wavelength_x) % two_pi),
            phase_y=float((self.phase_y + two_pi * dy / self.wavelength_y) % two_pi),
            bounds=_shift_bounds(self.bounds, dx, dy))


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


@dataclasses.dataclass(frozen=True, eq=False)
class HeightmapTerrain(Terrain):
    """A gridded heightmap (any 2-D array, e.g. a DEM) with C1 bicubic interpolation.

    ``heights[j, i]`` is the height (m) at ``x = origin[0] + i * cell_size[0]``,
    ``y = origin[1] + j * cell_size[1]``; rows run along y. ``cell_size`` is a number
    or an (dx, dy) pair in metres. The grid needs at least 2 x 2 samples, finite values
    (NaN holes in a DEM must be filled first) and positive cell sizes. Interpolation
    is Catmull-Rom (cubic convolution): it reproduces the samples, and its gradient is
    continuous and is the exact derivative of the interpolated height. Queries outside
    the rectangle are evaluated at the nearest border point.
    """

    heights: Any = dataclasses.field(repr=False, default=None)
    cell_size: Any = 1.0
    origin: Any = (0.0, 0.0)
    bounds: Bounds = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        if self.heights is None:
            raise ValueError("HeightmapTerrain.heights is required (a 2-D array)")
        try:
            z = np.array(self.heights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError("HeightmapTerrain.heights must be a numeric 2-D array") from exc
        if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
            raise ValueError(
                f"HeightmapTerrain.heights must be 2-D with at least 2x2 samples, got shape {z.shape}"
            )
        if not np.all(np.isfinite(z)):
            bad = int(np.size(z) - np.count_nonzero(np.isfinite(z)))
            raise ValueError(
                f"HeightmapTerrain.heights has {bad} non-finite value(s) (NaN/inf); "
                "fill DEM holes before loading"
            )
        if float(np.max(np.abs(z))) > MAX_HEIGHT:
            raise ValueError(f"HeightmapTerrain.heights must lie within ±{MAX_HEIGHT:g} m, got a largest "
                             f"|height| of {float(np.max(np.abs(z))):g}")
        try:
            cs = np.broadcast_to(np.asarray(self.cell_size, dtype=np.float64), (2,)).copy()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"HeightmapTerrain.cell_size must be a number or an (dx, dy) pair, "
                             f"got {self.cell_size!r}") from exc
        if not np.all(np.isfinite(cs)) or np.any(cs < MIN_POSITIVE) or np.any(cs > MAX_ABS):
            raise ValueError(f"HeightmapTerrain.cell_size must be in [{MIN_POSITIVE:g}, {MAX_ABS:g}] m, "
                             f"got {self.cell_size!r}")
        org = check_array("HeightmapTerrain", "origin", self.origin, shape=(2,))
        z.setflags(write=False)
        cs.setflags(write=False)
        set_field(self, "heights", z)
        set_field(self, "cell_size", cs)
        set_field(self, "origin", org)
        ny, nx = z.shape
        set_field(
            self,
            "bounds",
            Bounds(org[0], org[0] + (nx - 1) * cs[0], org[1], org[1] + (ny - 1) * cs[1]),
        )
        set_field(self, "_cache", {})

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx)."""
        return self.heights.shape  # type: ignore[no-any-return]

    def _padded(self, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
        """Flat padded grid in ``dtype`` and the 16 flat offsets of a cell's samples."""
        cache: dict = self.__dict__["_cache"]
        key = np.dtype(dtype).str
        if key not in cache:
            padded = _pad_linear(self.heights).astype(dtype)
            width = padded.shape[1]
            offsets = (np.arange(4)[:, None] * width + np.arange(4)[None, :]).reshape(16, 1)
            cache[key] = (padded.ravel(), offsets)
        return cache[key]  # type: ignore[no-any-return]

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        flat, offsets = self._padded(x.dtype)
        return bicubic(flat, offsets, self.shape, self.origin, self.cell_size, x, y)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def shifted(self, dx: float, dy: float) -> Terrain:
        if dx == 0.0 and dy == 0.0:
            return self
        return HeightmapTerrain(heights=self.heights, cell_size=self.cell_size,
                                origin=(self.origin[0] - dx, self.origin[1] - dy))

    @classmethod
    def from_terrain(
        cls, terrain: Terrain, nx: int, ny: int | None = None
    ) -> HeightmapTerrain:
        """Sample another terrain on an nx-by-ny grid over its bounds."""
        ny = nx if ny is None else ny
        check_int("HeightmapTerrain.from_terrain", "nx", nx, minimum=2)
        check_int("HeightmapTerrain.from_terrain", "ny", ny, minimum=2)
        b = terrain.bounds
        _, _, z = terrain.sample_grid(nx, ny)
        return cls(
            heights=z,
            cell_size=((b.xmax - b.xmin) / (nx - 1), (b.ymax - b.ymin) / (ny - 1)),
            origin=(b.xmin, b.ymin),
        )

    @classmethod
    def from_file(
        cls, path: str | os.PathLike, cell_size: Any = None, origin: Any = None
    ) -> HeightmapTerrain:
        """Load a ``.npy`` array, or a ``.npz`` with ``heights`` (and optionally
        ``cell_size`` and ``origin``). Arguments given here override the file's."""
        path = os.fspath(path)
        if not os.path.exists(path):
            raise ValueError(f"heightmap file not found: {path!r}")
        if not os.path.isfile(path):
            raise ValueError(f"heightmap path {path!r} is a folder, not a .npy/.npz file")
        if not path.endswith((".npy", ".npz")):
            raise ValueError(f"heightmap file must be .npy or .npz, got {path!r}")
        if os.path.getsize(path) == 0:
            raise ValueError(f"heightmap file {path!r} is empty")
        try:
            if path.endswith(".npz"):
                with np.load(path, allow_pickle=False) as data:
                    if "heights" not in data:
                        raise ValueError(
                            f"{path!r} has no 'heights' array (found {sorted(data.files)})"
                        )
                    z = data["heights"]
                    cs = data["cell_size"] if "cell_size" in data else 1.0
                    org = data["origin"] if "origin" in data else (0.0, 0.0)
            else:
                z = np.load(path, allow_pickle=False)
                cs, org = 1.0, (0.0, 0.0)
        except ValueError as exc:
            if str(exc).startswith(repr(path)):
                raise
            raise ValueError(f"heightmap file {path!r} cannot be read (truncated, not a numpy file, or holding "
                             f"Python objects): {exc}") from exc
        except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise ValueError(f"heightmap file {path!r} cannot be read (truncated or not a numpy file): "
                             f"{type(exc).__name__}: {exc}") from exc
        if not isinstance(z, np.ndarray) or z.dtype.kind not in "biuf":
            raise ValueError(f"heightmap file {path!r} holds a {getattr(z, 'dtype', type(z))} array, "
                             "not numbers")
        return cls(
            heights=z,
            cell_size=cs if cell_size is None else cell_size,
            origin=org if origin is None else origin,
        )

    @classmethod
    def from_geotiff(cls, path: str | os.PathLike, band: int = 1, scale: float = 1.0,
                     vertical_scale: float | None = None) -> HeightmapTerrain:
        """Load a DEM from a GeoTIFF (optional extra ``geo``: ``pip install
        "undulating_marl[geo]"``, i.e. rasterio). The raster must be north-up (no
        rotation) in a projected CRS in metres (e.g. UTM); geographic degrees are refused,
        since a degree is not a length: reproject first (``gdalwarp -t_srs EPSG:326xx``).
        Rows run from the top (north) in the file; they are flipped so that ours run along
        +y; a raster whose columns run west (negative x pixel size) is flipped the same
        way, so ours run along +x. Nodata cells are refused, with their count: fill them
        first. A CRS whose unit is not the metre (US survey feet, say) is refused too: the
        heights' unit cannot be told from it, so reproject to a metre CRS. A raster
        without a CRS is read as metres. Rasters of more than :data:`MAX_GEOTIFF_CELLS`
        cells are refused before reading (crop or resample them first, e.g.
        ``gdal_translate -srcwin`` or ``-tr``), and a file that cannot be read whole
        (truncated, say) raises ``ValueError`` naming it.

        ``scale`` shrinks every axis alike (x, y and z: slopes are kept), for fitting a
        landscape to the robot: the map's coordinates are the file's times ``scale``
        (UTM metres x ``scale``; waypoints are given in these). ``vertical_scale``
        (default ``scale``) is the heights' factor *in place of* ``scale``, not on top of
        it: below ``scale`` it flattens the relief, above it exaggerates it, and
        ``vertical_scale=1`` keeps the file's heights whatever ``scale`` is. To cut a
        DEM into a bank of crops, see :func:`undulating_marl.core.splits.crops_of`."""
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ValueError(f"GeoTIFF not found: {path!r}")
        try:
            import rasterio
        except ImportError as exc:
            raise ImportError("reading GeoTIFFs needs rasterio: pip install 'undulating_marl[geo]'") from exc
        scale = check_positive("HeightmapTerrain.from_geotiff", "scale", scale)
        vs = scale if vertical_scale is None else check_positive("HeightmapTerrain.from_geotiff",
                                                                  "vertical_scale", vertical_scale)
        try:
            src = rasterio.open(path)
        except Exception as exc:  # rasterio raises its own RasterioIOError for non-rasters
            raise ValueError(f"{path!r} cannot be read as a raster: {exc}") from exc
        with src:
            band = check_int("HeightmapTerrain.from_geotiff", "band", band, minimum=1, maximum=src.count)
            t = src.transform
            if np.dtype(src.dtypes[band - 1]).kind not in "iuf":
                raise ValueError(f"{path!r}: band {band} holds {src.dtypes[band - 1]} values, not real heights")
            if src.crs is None and t.is_identity:
                raise ValueError(f"{path!r} has no georeferencing (no CRS and no geotransform), so neither its "
                                 "cell size nor its orientation is known; georeference it first, or load the array "
                                 "with HeightmapTerrain(heights=..., cell_size=...)")
            if t.b != 0 or t.d != 0:
                raise ValueError(f"{path!r} is rotated (transform {tuple(t)[:6]}); warp it north-up first")
            if src.crs is not None and src.crs.is_geographic:
                raise ValueError(f"{path!r} is in geographic coordinates ({src.crs}): cells are degrees, not "
                                 "metres; reproject it to a projected CRS (e.g. UTM) first")
            if src.crs is not None:
                try:
                    unit, factor = src.crs.linear_units_factor
                except Exception as exc:  # rasterio's CRSError: a geocentric or engineering CRS
                    raise ValueError(f"{path!r} is in a CRS without a linear unit on the ground ({src.crs}): "
                                     "reproject it to a projected metre CRS (e.g. UTM) first") from exc
                if abs(factor - 1.0) > 1e-12:
                    raise ValueError(f"{path!r} is in a CRS whose unit is the {unit} ({src.crs}), not the metre; "
                                     "reproject it to a metre CRS (e.g. UTM, gdalwarp -t_srs EPSG:326xx) and "
                                     "convert its heights to metres first")
            if src.width * src.height > MAX_GEOTIFF_CELLS:
                raise ValueError(f"{path!r} declares {src.width} x {src.height} cells, more than "
                                 f"{MAX_GEOTIFF_CELLS:,}; crop or resample it first (gdal_translate -srcwin or -tr)")
            try:
                z = src.read(band, masked=True)
            except Exception as exc:  # rasterio's RasterioIOError, for a truncated or damaged file
                raise ValueError(f"{path!r} cannot be read whole (truncated or damaged?): {exc}") from exc
        holes = int(np.ma.count_masked(z))
        if holes:
            raise ValueError(f"{path!r} has {holes} nodata cell(s) in band {band}; fill DEM holes before loading")
        z = np.asarray(np.ma.getdata(z), dtype=np.float64)
        dx, dy = abs(t.a), abs(t.e)
        if t.a < 0:  # the file's first column is its east edge: ours runs along +x
            z = z[:, ::-1]
            x0 = t.c + (z.shape[1] - 0.5) * t.a
        else:
            x0 = t.c + 0.5 * t.a  # cell centres
        if t.e < 0:  # the file's first row is its top (north) edge: ours runs along +y
            z = z[::-1]
            y0 = t.f + (z.shape[0] - 0.5) * t.e
        else:
            y0 = t.f + 0.5 * t.e
        return cls(heights=z * vs, cell_size=(dx * scale, dy * scale), origin=(x0 * scale, y0 * scale))

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> None:
        """Write ``heights``, ``cell_size`` and ``origin`` to a ``.npz`` file.

        Refuses to replace an existing file unless ``overwrite=True``.
        """
        path = os.fspath(path)
        if not path.endswith(".npz"):
            raise ValueError(f"heightmap save path must end in .npz, got {path!r}")
        if os.path.exists(path) and not overwrite:
            raise ValueError(f"{path!r} exists; pass overwrite=True to replace it")
        np.savez(path, heights=self.heights, cell_size=self.cell_size, origin=self.origin)


#: The most cells :meth:`HeightmapTerrain.from_geotiff` reads (25 M, 200 MB as float64):
#: a larger raster is refused before a byte of it is read.
MAX_GEOTIFF_CELLS = 25_000_000

#: The default procedural field's steepness: the 99th-percentile slope, in degrees.
DEFAULT_STEEPNESS_DEG = 10.0


@dataclasses.dataclass(frozen=True, eq=False)
class ProceduralTerrain(Terrain):
    """A seeded, smooth random field, reproducible from ``seed``.

    Spectral synthesis: white Gaussian noise on a ``resolution`` x ``resolution`` grid
    over ``bounds`` is filtered with the power spectrum
    ``P(k) ~ (1 + (k * feature_size / 2 pi)^2) ^ -(1 + 2 * (1 - roughness))``.
    ``feature_size`` (m) is the size of the main hills; ``roughness`` in [0, 1] adds
    small-scale detail (0: smooth rolling hills, 1: rough). The grid is then a
    :class:`HeightmapTerrain`.

    How tall the field is, one of (never both):

    * ``steepness`` (degrees, in (0, 80)): the field is scaled so that the 99th
      percentile of its slope (the interpolated surface's, at the grid's nodes and
      midpoints) is this angle. Every seed is then equally
      steep. The default, used when neither is given, is
      :data:`DEFAULT_STEEPNESS_DEG` = 10 degrees: drivable for the default robot, whose
      first tipping angle is 26.6 degrees nose down. On seeds 0-199 of the default
      field the median slope is 3.9 degrees and the steepest point of any seed 19.1
      degrees, so no start and no path topples the default robot (measured on the
      interpolated surface by ``tests/core/test_terrain.py``).
    * ``amplitude`` (m): the field is scaled so that its largest ``|height|`` is this. Its
      steepness then depends on the seed and on ``feature_size``; the v0 default
      (amplitude 6 m, feature size 40 m) was steeper than 26.6 degrees over 5-24% of
      its area. Choose a steep field deliberately, e.g. ``steepness=30``.

    ``max_slope_deg`` and ``slope_percentile(q)`` report the slopes of the built field.
    """

    seed: int = 0
    amplitude: float | None = None
    feature_size: float = 40.0
    roughness: float = 0.3
    resolution: int = 129
    bounds: Bounds = DEFAULT_BOUNDS
    steepness: float | None = None

    def __post_init__(self) -> None:
        check_int("ProceduralTerrain", "seed", self.seed, minimum=0)
        if self.amplitude is not None and self.steepness is not None:
            raise ValueError("ProceduralTerrain: give amplitude or steepness, not both "
                             f"(got amplitude={self.amplitude!r}, steepness={self.steepness!r})")
        if self.amplitude is not None:
            set_field(self, "amplitude", check_range("ProceduralTerrain", "amplitude", self.amplitude,
                                                     0.0, MAX_HEIGHT))
        if self.steepness is not None:
            set_field(self, "steepness", check_range("ProceduralTerrain", "steepness", self.steepness,
                                                     0.0, 80.0, inclusive=False))
        set_field(self, "feature_size", check_positive("ProceduralTerrain", "feature_size", self.feature_size))
        set_field(self, "roughness", check_range("ProceduralTerrain", "roughness", self.roughness, 0.0, 1.0))
        check_int("ProceduralTerrain", "resolution", self.resolution, minimum=8, maximum=MAX_RESOLUTION)
        b = _as_bounds(self.bounds)
        set_field(self, "bounds", b)
        n = int(self.resolution)
        rng = np.random.default_rng(self.seed)
        noise = rng.standard_normal((n, n))
        fy = np.fft.fftfreq(n, d=b.size[1] / (n - 1))
        fx = np.fft.rfftfreq(n, d=b.size[0] / (n - 1))
        k = 2.0 * np.pi * np.sqrt(fx[None, :] ** 2 + fy[:, None] ** 2)
        exponent = 1.0 + 2.0 * (1.0 - self.roughness)
        amp_filter = (1.0 + (k * self.feature_size / (2.0 * np.pi)) ** 2) ** (-0.5 * exponent)
        amp_filter[0, 0] = 0.0  # zero mean
        z = np.fft.irfft2(np.fft.rfft2(noise) * amp_filter, s=(n, n))
        cell = (b.size[0] / (n - 1), b.size[1] / (n - 1))
        if self.amplitude is not None:
            peak = float(np.max(np.abs(z)))
            z = z * (self.amplitude / peak) if peak > 0 else np.zeros_like(z)
        else:
            steep = DEFAULT_STEEPNESS_DEG if self.steepness is None else self.steepness
            # slopes are linear in the heights: measure the unscaled field, then scale it
            q = float(np.percentile(_surface_slopes(HeightmapTerrain(heights=z, cell_size=cell)), 99.0))
            z = z * (np.tan(np.radians(steep)) / q) if q > 0 else np.zeros_like(z)
        hm = HeightmapTerrain(heights=z, cell_size=cell, origin=(b.xmin, b.ymin))
        set_field(self, "heightmap", hm)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.heightmap.evaluate(x, y)  # type: ignore[attr-defined, no-any-return]

    def shifted(self, dx: float, dy: float) -> Terrain:
        if dx == 0.0 and dy == 0.0:
            return self
        # the field depends on the grid's size, not on where it lies: the same heights
        return dataclasses.replace(self, bounds=_shift_bounds(self.bounds, dx, dy))

    def slope_percentile(self, q: float) -> float:
        """The q-th percentile (0-100) of the slope angle of the interpolated surface,
        sampled at the grid's nodes and cell midpoints, in degrees."""
        slopes = self.__dict__.get("_slopes")
        if slopes is None:
            slopes = _surface_slopes(self.heightmap)  # type: ignore[attr-defined]
            self.__dict__["_slopes"] = slopes
        return float(np.degrees(np.arctan(np.percentile(slopes, q))))

    @property
    def max_slope_deg(self) -> float:
        """The steepest slope of the interpolated surface (nodes and midpoints), degrees."""
        return self.slope_percentile(100.0)


def _surface_slopes(hm: HeightmapTerrain) -> np.ndarray:
    """``|grad h|`` (m/m) of the interpolated surface on the grid refined twice (every node
    and every cell's edge and centre midpoints): between nodes the bicubic surface can be
    steeper than the nodes' central differences."""
    ny, nx = hm.shape
    xs = hm.origin[0] + np.arange(2 * nx - 1) * (0.5 * hm.cell_size[0])
    ys = hm.origin[1] + np.arange(2 * ny - 1) * (0.5 * hm.cell_size[1])
    gx, gy = np.meshgrid(xs, ys)
    _, hx, hy = hm.evaluate(gx, gy)
    return np.sqrt(hx * hx + hy * hy)


#: The narrowest terrace riser accepted (m, riser_fraction x step_length): about the
#: default robot's wheelbase (1.2 m). The pose follows the ground's normal under a
#: robot's centre, which cannot represent steps shorter than the robot.
MIN_TERRACE_RISER = 1.0


@dataclasses.dataclass(frozen=True)
class TerracesTerrain(Terrain):
    """Terraces: flat benches ``step_length`` (m) deep, joined by smooth risers
    ``step_height`` (m) high, rising along the direction ``direction`` (rad,
    counter-clockwise from +x). A fraction ``riser_fraction`` of each step is riser,
    shaped by the C1 smoothstep t^2 (3 - 2t), so height and gradient are continuous:

        u = x cos(direction) + y sin(direction) + offset,   k = floor(u / L),
        t = clip((u / L - k - (1 - r)) / r, 0, 1),          h = height0 + H (k + t^2 (3 - 2t)).

    The steepest slope, at the middle of each riser, is atan(1.5 H / (r L)): with the
    defaults (H 1.5 m, L 20 m, r 0.4) 15.7 degrees, drivable for the default robot, whose
    first tipping angle is 26.6 degrees. Benches are flat (a robot parks stably there)
    and risers are where tilt matters, so the ground alternates the two regimes. Risers
    narrower than :data:`MIN_TERRACE_RISER` are refused, and so are heights beyond
    ±``MAX_HEIGHT`` over the bounds (as for every kind).
    """

    step_height: float = 1.5
    step_length: float = 20.0
    riser_fraction: float = 0.4
    direction: float = 0.0
    offset: float = 0.0
    """Added to u: shifts the steps along ``direction`` (m)."""
    height0: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        set_field(self, "step_height", check_range("TerracesTerrain", "step_height", self.step_height, 0.0,
                                                   MAX_HEIGHT))
        set_field(self, "step_length", check_positive("TerracesTerrain", "step_length", self.step_length))
        set_field(self, "riser_fraction", check_range("TerracesTerrain", "riser_fraction", self.riser_fraction,
                                                      1e-3, 1.0))
        for name in ("direction", "offset", "height0"):
            set_field(self, name, check_real("TerracesTerrain", name, getattr(self, name)))
        set_field(self, "bounds", _as_bounds(self.bounds))
        riser = self.riser_fraction * self.step_length
        if riser < MIN_TERRACE_RISER:
            raise ValueError(f"TerracesTerrain: risers {riser:.10g} m wide (riser_fraction x step_length) are finer "
                             f"than the robot-sized ground the pose model resolves; they must be at least "
                             f"{MIN_TERRACE_RISER:g} m (the pose reads the ground's normal at a robot's centre, "
                             "so steps shorter than a robot alias into flat benches or cliffs)")
        cx, cy = _corners(self.bounds)
        u = (cx * np.cos(self.direction) + cy * np.sin(self.direction) + self.offset) / self.step_length
        _check_height_range("TerracesTerrain", self.height0 + self.step_height * float(np.floor(u.min())),
                            self.height0 + self.step_height * (float(np.floor(u.max())) + 1.0))

    @property
    def max_slope_deg(self) -> float:
        """The steepest slope (degrees), at the middle of every riser."""
        return float(np.degrees(np.arctan(1.5 * self.step_height / (self.riser_fraction * self.step_length))))

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        dt = x.dtype.type
        c, s = np.cos(self.direction), np.sin(self.direction)
        q = (x * dt(c) + y * dt(s) + dt(self.offset)) * dt(1.0 / self.step_length)
        k = np.floor(q)
        r = dt(self.riser_fraction)
        t = np.clip((q - k - (dt(1.0) - r)) / r, dt(0.0), dt(1.0))
        h = dt(self.height0) + dt(self.step_height) * (k + t * t * (dt(3.0) - dt(2.0) * t))
        dh = dt(self.step_height) * dt(6.0) * t * (dt(1.0) - t) / (r * dt(self.step_length))  # dh/du
        return h, dh * dt(c), dh * dt(s)

    def shifted(self, dx: float, dy: float) -> Terrain:
        if dx == 0.0 and dy == 0.0:
            return self
        du = self.offset + dx * np.cos(self.direction) + dy * np.sin(self.direction)
        whole = float(np.floor(du / self.step_length))  # whole steps go into height0: offset stays small
        return dataclasses.replace(self, offset=float(du - whole * self.step_length),
                                   height0=self.height0 + whole * self.step_height,
                                   bounds=_shift_bounds(self.bounds, dx, dy))


class ShiftedTerrain(Terrain):
    """``base`` seen from a frame moved by ``offset`` (see :meth:`Terrain.shifted`):
    queries are moved back in float64, so precision does not depend on the offset,
    and answered in the query's dtype."""

    def __init__(self, base: Terrain, offset: tuple[float, float]):
        self.base = base
        self.offset = (float(offset[0]), float(offset[1]))
        self.bounds = _shift_bounds(base.bounds, *self.offset)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        h, hx, hy = self.base.evaluate(x.astype(np.float64) + self.offset[0], y.astype(np.float64) + self.offset[1])
        return (np.asarray(h, dtype=x.dtype), np.asarray(hx, dtype=x.dtype), np.asarray(hy, dtype=x.dtype))

    def for_env(self, b: int) -> Terrain:
        base = self.base.for_env(b)
        return self if base is self.base else ShiftedTerrain(base, self.offset)

    def for_envs(self, start: int, stop: int) -> Terrain:
        base = self.base.for_envs(start, stop)
        return self if base is self.base else ShiftedTerrain(base, self.offset)

    def shifted(self, dx: float, dy: float) -> Terrain:
        return self.base.shifted(self.offset[0] + dx, self.offset[1] + dy)


#: Terrain kind name -> class (``terrain="name"`` with ``terrain_params`` its fields).
TERRAIN_KINDS: dict[str, type[Terrain]] = {
    "flat": FlatTerrain,
    "slope": SlopeTerrain,
    "hills": GaussianHillsTerrain,
    "sinusoid": SinusoidalTerrain,
    "heightmap": HeightmapTerrain,
    "procedural": ProceduralTerrain,
    "terraces": TerracesTerrain,
}


def make_terrain(spec: Any = "procedural", params: Mapping[str, Any] | None = None) -> Terrain:
    """Build a terrain from a kind name and parameters, an array, a file or an object.

    ``spec`` may be a :class:`Terrain` (returned as is), one of :data:`TERRAIN_KINDS`
    (``params`` are its fields; unknown names raise ``ValueError``), a 2-D array
    (a heightmap with ``params`` ``cell_size``/``origin``), a path to a
    ``.npy``/``.npz`` heightmap file, or a path to a GeoTIFF DEM (``.tif``/``.tiff``,
    ``params`` those of :meth:`HeightmapTerrain.from_geotiff`; extra ``geo``).
    """
    params = dict(params or {})
    if isinstance(spec, Terrain):
        if params:
            raise ValueError(f"terrain params {sorted(params)} given with a terrain object")
        return spec
    for suffixes, load, accepted in (((".npy", ".npz"), HeightmapTerrain.from_file, ("cell_size", "origin")),
                                     ((".tif", ".tiff"), HeightmapTerrain.from_geotiff,
                                      ("band", "scale", "vertical_scale"))):
        if isinstance(spec, (str, os.PathLike)) and os.fspath(spec).lower().endswith(suffixes):
            unknown = sorted(set(params) - set(accepted))
            if unknown:
                raise ValueError(f"terrain params {unknown} do not apply to a {suffixes[0]} file (it takes "
                                 f"{list(accepted)}); a file's terrain is one field, not a split with difficulties")
            return load(spec, **params)  # type: ignore[operator]
    if isinstance(spec, str):
        if spec not in TERRAIN_KINDS:
            raise ValueError(f"unknown terrain kind {spec!r}; known: {sorted(TERRAIN_KINDS)}")
        return from_mapping(TERRAIN_KINDS[spec], params)
    if isinstance(spec, np.ndarray) or isinstance(spec, (list, tuple)):
        return from_mapping(HeightmapTerrain, params, heights=spec)
    raise ValueError(f"cannot build a terrain from {type(spec).__name__}: {spec!r}")
