"""The ``procedural`` kind: a seeded random field (spectral synthesis) on a heightmap."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core._validation import (
    MAX_HEIGHT,
    MAX_RESOLUTION,
    check_int,
    check_positive,
    check_range,
    set_field,
)
from undulating_marl.core.terrain.base import (
    DEFAULT_BOUNDS,
    Bounds,
    Terrain,
    _as_bounds,
    _shift_bounds,
    terrain_kind,
)
from undulating_marl.core.terrain.heightmap import HeightmapTerrain, _surface_slopes

__all__ = ["ProceduralTerrain", "DEFAULT_STEEPNESS_DEG"]


#: The default procedural field's steepness: the 99th-percentile slope, in degrees.
DEFAULT_STEEPNESS_DEG = 10.0


@terrain_kind("procedural")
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
      midpoints) is this angle. Every seed is then equally steep. The default, used
      when neither is given, is
      :data:`~undulating_marl.core.terrain.procedural.DEFAULT_STEEPNESS_DEG` = 10
      degrees: drivable for the default robot, whose first tipping angle is 26.6
      degrees nose down. On seeds 0-199 of the default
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

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses: its heightmap's."""
        return self.heightmap.compiled_form(batch, dtype)  # type: ignore[attr-defined]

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
