"""The ``hills`` kind: a sum of Gaussian hills, evaluated by a compiled kernel
(``_terrain_kernels.terrain_at``; its numpy statement is in ``tests/reference``)."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels
from undulating_marl.core._validation import MIN_POSITIVE, check_array, check_int, check_real, set_field
from undulating_marl.core.terrain.base import (
    DEFAULT_BOUNDS,
    Bounds,
    Terrain,
    _as_bounds,
    _check_height_range,
    _prepare,
    _shift_bounds,
    terrain_kind,
)

__all__ = ["GaussianHillsTerrain"]


@terrain_kind("hills")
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

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses (``_terrain_kernels``)."""
        return _terrain_kernels.hills_arrays(self, batch, dtype)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not (type(x) is np.ndarray and type(y) is np.ndarray and x.dtype == y.dtype
                and x.dtype.kind == "f" and x.shape == y.shape):  # else what _prepare does
            x, y = _prepare(x, y)
        shape = x.shape
        # g_i = a_i exp(-r_i^2 / (2 s_i^2)); d g_i / dx = g_i k_i dx_i, summed in hill order
        # (compiled: _terrain_kernels.terrain_points; reference in tests/reference).
        h, hx, hy = _terrain_kernels.evaluate_points(self.compiled_form(1, x.dtype), x.reshape(1, -1),
                                                     y.reshape(1, -1), x.dtype)
        return h.reshape(shape), hx.reshape(shape), hy.reshape(shape)
