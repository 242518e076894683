"""The ``slope`` kind: a plane."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels
from undulating_marl.core._validation import check_real, set_field
from undulating_marl.core.terrain.base import (
    DEFAULT_BOUNDS,
    Bounds,
    Terrain,
    _as_bounds,
    _check_height_range,
    _corners,
    _prepare,
    _shift_bounds,
    terrain_kind,
)

__all__ = ["SlopeTerrain"]


@terrain_kind("slope")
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

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses (``_terrain_kernels``)."""
        return _terrain_kernels.constant_arrays(self.height0, self.slope_x, self.slope_y, batch, dtype)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        h = self.height0 + self.slope_x * x + self.slope_y * y
        return h, np.full_like(x, self.slope_x), np.full_like(x, self.slope_y)

    def shifted(self, dx: float, dy: float) -> Terrain:
        return dataclasses.replace(self, height0=self.height0 + self.slope_x * dx + self.slope_y * dy,
                                   bounds=_shift_bounds(self.bounds, dx, dy))
