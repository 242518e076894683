"""The ``flat`` kind: constant height."""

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
    _prepare,
    _shift_bounds,
    terrain_kind,
)

__all__ = ["FlatTerrain"]


@terrain_kind("flat")
@dataclasses.dataclass(frozen=True)
class FlatTerrain(Terrain):
    """Flat ground at a constant height ``height0`` (m)."""

    height0: float = 0.0
    bounds: Bounds = DEFAULT_BOUNDS

    def __post_init__(self) -> None:
        set_field(self, "height0", check_real("FlatTerrain", "height0", self.height0))
        set_field(self, "bounds", _as_bounds(self.bounds))
        _check_height_range("FlatTerrain", self.height0, self.height0)

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses (``_terrain_kernels``)."""
        return _terrain_kernels.constant_arrays(self.height0, 0.0, 0.0, batch, dtype)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        zero = np.zeros_like(x)
        return zero + self.height0, zero, zero.copy()

    def shifted(self, dx: float, dy: float) -> Terrain:
        return dataclasses.replace(self, bounds=_shift_bounds(self.bounds, dx, dy))
