"""Start poses: where and how the robots of an episode start.

:func:`sample_starts` draws, for each environment, n positions in the start square
(``start_spread`` metres, centred on the field) at least three body radii apart, each on
ground where the robot's stability margin is at least ``start_margin`` whatever its
heading (:func:`~undulating_marl.core.robot.worst_margin`), and a uniform heading per robot. It is pure
apart from the generator it is handed, which it advances in a fixed order: a batch's
environment 0 starts like a single env reset from the same seed, and where every drawn
point is stable the draws are those of the spacing rule alone.

The rule is sequential rejection sampling: candidates are drawn uniformly in the square,
one (x, y) pair after another, and a candidate is kept when ``np.hypot`` puts it at least
the spacing from every point kept so far; when n are kept, the unstable ones are dropped
and drawing goes on, up to ``1000 n`` candidates per environment. The search finds the
points a candidate could be too close to in a uniform grid of cells at least the spacing
wide (only the 3 x 3 cells around it), and rules out most candidates of a block at once
with numpy, so a team costs about linear time in n rather than n^2. It draws the same
numbers and keeps the same candidates in the same order as checking every kept point
would (``tests/core/test_starts.py`` compares the two draw for draw): candidates are drawn
in blocks, and the generator is wound back to just after the last one used.
"""

from __future__ import annotations

import math

import numpy as np

from undulating_marl.core._validation import check_int, check_positive, check_real
from undulating_marl.core.robot import RobotConfig, SimConfig, worst_margin
from undulating_marl.core.terrain import Terrain

__all__ = ["sample_starts", "stable_ground"]

#: Candidates drawn per environment before giving up, per robot.
ATTEMPTS_PER_ROBOT = 1000
#: Most candidates drawn at once.
_BLOCK = 1 << 14
#: Squared distances within this relative band of the squared spacing are decided by
#: ``np.hypot`` itself (the rule), the others by the squared distance (far cheaper).
_BAND = 1e-9
#: Cells are this much wider than the spacing, so that rounding in the cell index can
#: never put two points closer than the spacing more than one cell apart.
_CELL_SLACK = 1e-6


def stable_ground(points: np.ndarray, terrain: Terrain, robot: RobotConfig, sim: SimConfig,
                  start_margin: float) -> np.ndarray:
    """(k,) bool: the ground at each point (k, 2) is stable enough to start on."""
    dt = sim.np_dtype
    _, hx, hy = terrain.evaluate(points[:, 0].astype(dt), points[:, 1].astype(dt))
    grad = np.stack([hx, hy], axis=-1).astype(np.float64)
    return worst_margin(grad, robot) >= start_margin  # type: ignore[no-any-return]


class _Grid:
    """The points kept so far and a uniform grid of cells over the start square, each
    cell at least the spacing wide, so that a point closer than the spacing to a
    candidate lies in the 3 x 3 cells around the candidate's.

    Points are numbered as they are kept (``order`` lists the numbers of those still
    kept, in the order kept). Cell (i, j) is row ``(i + 1) * width + j + 1`` of ``qx``,
    ``qy`` and ``ids``: the coordinates (+inf where free) and numbers of its points, for
    the block checks (a ring of empty cells spares bounds checks); ``where`` maps a
    cell row to its points' numbers for the one-candidate checks."""

    def __init__(self, low: tuple[float, float], side: float, min_d: float, n: int) -> None:
        self.low = np.array(low, dtype=np.float64)
        self.min_d = min_d
        lo2 = min_d * min_d
        self.lo2, self.hi2 = lo2 * (1.0 - _BAND), lo2 * (1.0 + _BAND)
        # At most about 4 n cells, so that a wide square with few robots stays small.
        cells = min(math.floor(side / (min_d * (1.0 + _CELL_SLACK))), 2 * math.isqrt(n) + 16)
        self.cells = max(1, cells)
        self.cell = side / self.cells  # >= the spacing whenever there are 2+ cells a side
        self.width = w = self.cells + 2
        self.around = [0] + [a * w + b for a in (-1, 0, 1) for b in (-1, 0, 1) if a or b]  # own cell first
        self.qx = np.full((w * w, 4), np.inf)
        self.qy = np.full((w * w, 4), np.inf)
        self.ids = np.full((w * w, 4), -1, dtype=np.int64)
        self.fill = np.zeros(w * w, dtype=np.int64)
        self.where: dict[int, list[int]] = {}
        self.xy: list[tuple[float, float]] = []  # by number
        self.cell_rows: list[int] = []  # by number
        self.order: list[int] = []

    def cell_of(self, c: np.ndarray) -> np.ndarray:
        """(m,) cell rows of the points c (m, 2)."""
        ij = np.clip(np.floor((c - self.low) / self.cell).astype(np.int64), 0, self.cells - 1) + 1
        return ij[:, 0] * self.width + ij[:, 1]  # type: ignore[no-any-return]

    def clear(self) -> None:
        rows = np.unique(self.cell_rows) if self.cell_rows else np.empty(0, np.int64)
        self.qx[rows], self.qy[rows], self.ids[rows], self.fill[rows] = np.inf, np.inf, -1, 0
        self.where.clear()
        self.xy.clear()
        self.cell_rows.clear()
        self.order.clear()

    def team(self) -> np.ndarray:
        """(k, 2) the points kept, in the order kept."""
        xy = self.xy
        return np.array([xy[k] for k in self.order], dtype=np.float64).reshape(-1, 2)

    def add(self, px: float, py: float, cell: int) -> None:
        k = len(self.xy)
        self.xy.append((px, py))
        self.cell_rows.append(cell)
        self.order.append(k)
        self.where.setdefault(cell, []).append(k)
        f = self.fill[cell]
        if f == self.qx.shape[1]:  # only where cells are wider than the spacing
            self.qx = np.concatenate([self.qx, np.full_like(self.qx, np.inf)], axis=1)
            self.qy = np.concatenate([self.qy, np.full_like(self.qy, np.inf)], axis=1)
            self.ids = np.concatenate([self.ids, np.full_like(self.ids, -1)], axis=1)
        self.qx[cell, f], self.qy[cell, f], self.ids[cell, f] = px, py, k
        self.fill[cell] = f + 1

    def keep(self, good: np.ndarray) -> None:
        """Drop the points of the team where ``good`` is False, keeping the others' order."""
        gone = [k for k, g in zip(self.order, good.tolist(), strict=True) if not g]
        self.order = [k for k, g in zip(self.order, good.tolist(), strict=True) if g]
        for k in gone:
            cell = self.cell_rows[k]
            self.where[cell].remove(k)
            last = self.fill[cell] - 1
            f = int(np.flatnonzero(self.ids[cell] == k)[0])  # moved into its slot: the cell's last
            self.qx[cell, f], self.qy[cell, f], self.ids[cell, f] = (self.qx[cell, last], self.qy[cell, last],
                                                                    self.ids[cell, last])
            self.qx[cell, last], self.qy[cell, last], self.ids[cell, last] = np.inf, np.inf, -1
            self.fill[cell] = last

    def surely_near(self, c: np.ndarray, cells: np.ndarray) -> np.ndarray:
        """(m,) bool: candidate c[k] (in cell row cells[k]) is closer than the spacing to
        a kept point, and not within rounding of it (those are left to :meth:`near`)."""
        near = np.zeros(len(c), dtype=bool)
        if not self.order:
            return near
        todo = np.arange(len(c))
        x, y = c[:, 0:1], c[:, 1:2]
        for off in self.around:  # each cell around, for the candidates not yet ruled out
            rows = cells[todo] + off
            hit = ((x[todo] - self.qx[rows]) ** 2 + (y[todo] - self.qy[rows]) ** 2 < self.lo2).any(axis=1)
            near[todo[hit]] = True
            todo = todo[~hit]
            if not len(todo):
                break
        return near

    def near(self, p: np.ndarray, px: float, py: float, cell: int) -> bool:
        """The rule itself for one candidate: some kept point q has
        ``np.hypot(*(p - q)) < spacing``."""
        lo2, hi2, xy, where = self.lo2, self.hi2, self.xy, self.where
        for off in self.around:
            for k in where.get(cell + off, ()):
                qx, qy = xy[k]
                dx, dy = px - qx, py - qy
                d2 = dx * dx + dy * dy
                if d2 < lo2 or (d2 <= hi2 and np.hypot(*(p - np.array(xy[k]))) < self.min_d):  # the rule at the edge
                    return True
        return False


def _check_inputs(rng: np.random.Generator, count: int, n: int, terrain: Terrain, start_spread: float,
                  start_margin: float) -> tuple[int, int, float, float]:
    if not isinstance(rng, np.random.Generator):
        raise ValueError(f"sample_starts.rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(terrain, Terrain):
        raise ValueError(f"sample_starts.terrain must be a Terrain, got {type(terrain).__name__}")
    return (check_int("sample_starts", "count", count, minimum=0), check_int("sample_starts", "n", n, minimum=0),
            check_positive("sample_starts", "start_spread", start_spread),
            check_real("sample_starts", "start_margin", start_margin))


def sample_starts(rng: np.random.Generator, count: int, n: int, terrain: Terrain, robot: RobotConfig,
                  sim: SimConfig, start_spread: float, start_margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions (count, n, 2) and headings (count, n) of ``count`` environments of
    ``n`` robots (see the module docstring); ``ValueError`` says why when the start
    square cannot hold them, or names the argument that is not valid."""
    count, n, start_spread, start_margin = _check_inputs(rng, count, n, terrain, start_spread, start_margin)
    cx, cy = terrain.bounds.center
    half = 0.5 * min(start_spread, *terrain.bounds.size)
    min_d = 3.0 * robot.body_radius
    pos = np.empty((count, n, 2))
    psi = np.empty((count, n))
    unstable = 0
    whole = terrain
    grid = _Grid((cx - half, cy - half), 2.0 * half, min_d, n)
    bits = rng.bit_generator
    for b in range(count):
        terrain = whole.for_env(b)  # a bank's view: this environment's field
        grid.clear()
        done = n == 0
        drawn, cap = 0, ATTEMPTS_PER_ROBOT * n
        kept_rate = 1.0  # share of the last block's candidates kept, to size the next block
        while not done and drawn < cap:
            missing = n - len(grid.order)
            size = min(cap - drawn, max(64, min(_BLOCK, int(1.25 * missing / kept_rate) + 16)))
            state = bits.state
            cand = rng.uniform(-half, half, (size, 2)) + (cx, cy)
            cells = grid.cell_of(cand)
            used = size  # candidates of the block the rule has seen
            start, kept = 0, 0
            while start < size and not done:
                # Ruled out at once against the points kept when the pass began; the others
                # go through the rule one by one, in order, against everything kept.
                rest = (np.arange(start, size) if size - start <= 32 else  # a few: one by one
                        start + np.flatnonzero(~grid.surely_near(cand[start:], cells[start:])))
                start = size
                for k, (px, py), cell in zip(rest.tolist(), cand[rest].tolist(), cells[rest].tolist(),
                                             strict=True):
                    if grid.near(cand[k], px, py, cell):
                        continue
                    grid.add(px, py, cell)
                    kept += 1
                    if len(grid.order) == n:
                        # Stability is checked once for the whole team (one terrain call);
                        # unstable points are dropped and drawn again.
                        ok = stable_ground(grid.team(), terrain, robot, sim, start_margin)
                        if ok.all():
                            done, used = True, k + 1
                        else:
                            unstable += int((~ok).sum())
                            grid.keep(ok)
                            start = k + 1  # the rest of the block, against the points left
                        break
            if used < size:  # wind the generator back to just after the last candidate used
                bits.state = state
                rng.uniform(-half, half, (used, 2))
            drawn += used
            kept_rate = max(1e-3, (kept + 1) / used)
        if not done:
            why = (f"{unstable} of the points drawn were on ground too steep to start on (stability margin "
                   f"below start_margin={start_margin} for some heading); lower start_margin, move the start "
                   "square (start_spread) or use a gentler terrain" if unstable else "raise start_spread")
            raise ValueError(f"cannot place {n} robots {min_d} m apart in a {2 * half} m square: {why}")
        pos[b] = grid.team()
        # drawn per environment, so environment 0 of a batch starts like a single env
        psi[b] = rng.uniform(-np.pi, np.pi, n)
    return pos, psi
