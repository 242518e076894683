"""The ``terraces`` kind: flat benches joined by smooth risers."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core._validation import MAX_HEIGHT, check_positive, check_range, check_real, set_field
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

__all__ = ["TerracesTerrain", "MIN_TERRACE_RISER"]


#: The narrowest terrace riser accepted (m, riser_fraction x step_length): about the
#: default robot's wheelbase (1.2 m). The pose follows the ground's normal under a
#: robot's centre, which cannot represent steps shorter than the robot.
MIN_TERRACE_RISER = 1.0


@terrain_kind("terraces")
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
    narrower than :data:`~undulating_marl.core.terrain.terraces.MIN_TERRACE_RISER` are
    refused, and so are heights beyond ±``MAX_HEIGHT`` over the bounds (as for every kind).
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
