"""The ``sinusoid`` kind: an egg-crate of hills and hollows."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core._validation import check_positive, check_real, set_field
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

__all__ = ["SinusoidalTerrain"]


@terrain_kind("sinusoid")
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
