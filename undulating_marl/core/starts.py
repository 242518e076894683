"""Start poses: where and how the robots of an episode start.

:func:`sample_starts` draws, for each environment, n positions in the start square
(``start_spread`` metres, centred on the field) at least three body radii apart, each on
ground where the robot's stability margin is at least ``start_margin`` whatever its
heading (:func:`~undulating_marl.core.robot.worst_margin`), and a uniform heading per robot. It is pure
apart from the generator it is handed, which it advances in a fixed order: a batch's
environment 0 starts like a single env reset from the same seed, and where every drawn
point is stable the draws are those of the spacing rule alone.
"""

from __future__ import annotations

import numpy as np

from undulating_marl.core.robot import RobotConfig, SimConfig, worst_margin
from undulating_marl.core.terrain import Terrain

__all__ = ["sample_starts", "stable_ground"]


def stable_ground(points: np.ndarray, terrain: Terrain, robot: RobotConfig, sim: SimConfig,
                  start_margin: float) -> np.ndarray:
    """(k,) bool: the ground at each point (k, 2) is stable enough to start on."""
    dt = sim.np_dtype
    _, hx, hy = terrain.evaluate(points[:, 0].astype(dt), points[:, 1].astype(dt))
    grad = np.stack([hx, hy], axis=-1).astype(np.float64)
    return worst_margin(grad, robot) >= start_margin  # type: ignore[no-any-return]


def sample_starts(rng: np.random.Generator, count: int, n: int, terrain: Terrain, robot: RobotConfig,
                  sim: SimConfig, start_spread: float, start_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (count, n, 2) and headings (count, n) of ``count`` environments of
    ``n`` robots (see the module docstring); ``ValueError`` says why when the start
    square cannot hold them."""
    cx, cy = terrain.bounds.center
    half = 0.5 * min(start_spread, *terrain.bounds.size)
    min_d = 3.0 * robot.body_radius
    pos = np.empty((count, n, 2))
    psi = np.empty((count, n))
    unstable = 0
    whole = terrain
    for b in range(count):
        terrain = whole.for_env(b)  # a bank's view: this environment's field
        pts: list[np.ndarray] = []
        for _ in range(1000 * n):  # capped rejection sampling
            p = rng.uniform(-half, half, 2) + (cx, cy)
            if all(np.hypot(*(p - q)) >= min_d for q in pts):
                pts.append(p)
                if len(pts) == n:
                    # Stability is checked once for the whole team (one terrain call);
                    # unstable points are dropped and drawn again.
                    ok = stable_ground(np.array(pts), terrain, robot, sim, start_margin)
                    if ok.all():
                        break
                    unstable += int((~ok).sum())
                    pts = [q for q, good in zip(pts, ok, strict=True) if good]
        if len(pts) < n:
            why = (f"{unstable} of the points drawn were on ground too steep to start on (stability margin "
                   f"below start_margin={start_margin} for some heading); lower start_margin, move the start "
                   "square (start_spread) or use a gentler terrain" if unstable else "raise start_spread")
            raise ValueError(f"cannot place {n} robots {min_d} m apart in a {2 * half} m square: {why}")
        pos[b] = pts
        # drawn per environment, so environment 0 of a batch starts like a single env
        psi[b] = rng.uniform(-np.pi, np.pi, n)
    return pos, psi
