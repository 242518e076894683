"""A bank of heightmaps on one grid, so that every environment of a batch has its own field.

A :class:`TerrainBank` holds K fields ``heights[k]`` (K, ny, nx) sampled on one grid
(``cell_size``, ``origin``, hence one ``bounds``), each with a name and a difficulty in
[0, 1]. It is not itself evaluated: :meth:`TerrainBank.select` binds it to one field per
environment and gives a :class:`BankView`, a :class:`~undulating_marl.core.terrain.Terrain`
whose queries' leading axis runs over the environments (query ``x[b, ...]`` is answered
on field ``index[b]``; a view of one environment answers any shape). Interpolation is
the heightmap's Catmull-Rom (:func:`~undulating_marl.core.terrain.bicubic`) on one flat
array holding every padded field, so a batch on K fields costs about what it costs on
one heightmap (``benchmarks/bench_suite.py``, section ``bank``).

The env draws each environment's field at that environment's reset (``step.initial_state``,
uniformly among the fields whose difficulty is at most the current ``difficulty``, the
curriculum knob), keeps it for the episode, and says which in ``infos`` (``field``). The
named splits (``train``, ``test``, ``real``) are banks: see :mod:`undulating_marl.core.splits`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels
from undulating_marl.core._validation import MAX_HEIGHT, MIN_POSITIVE, check_array, set_field
from undulating_marl.core.terrain.base import Bounds, Terrain, _prepare
from undulating_marl.core.terrain.interpolation import padded_fields

__all__ = ["TerrainBank", "BankView"]


@dataclasses.dataclass(frozen=True, eq=False)
class TerrainBank:
    """K heightmaps on one grid; see the module docstring.

    ``heights`` (K, ny, nx) in metres (``heights[k, j, i]`` at ``x = origin[0] + i *
    cell_size[0]``, ``y = origin[1] + j * cell_size[1]``), ``names`` one label per field,
    ``difficulty`` one value in [0, 1] per field (default all 0), ``notes`` free text
    saying where the fields come from (shown in reports).
    """

    heights: Any = dataclasses.field(repr=False, default=None)
    cell_size: Any = 1.0
    origin: Any = (0.0, 0.0)
    names: Any = None
    difficulty: Any = None
    notes: str = ""
    bounds: Bounds = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        try:
            z = np.array(self.heights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError("TerrainBank.heights must be a numeric (K, ny, nx) array") from exc
        if z.ndim != 3 or z.shape[0] < 1 or z.shape[1] < 2 or z.shape[2] < 2:
            raise ValueError(f"TerrainBank.heights must be (K, ny, nx) with K >= 1 and at least 2x2 samples, "
                             f"got shape {z.shape}")
        if not np.all(np.isfinite(z)) or float(np.max(np.abs(z))) > MAX_HEIGHT:
            raise ValueError(f"TerrainBank.heights must be finite and within ±{MAX_HEIGHT:g} m")
        cs = np.broadcast_to(np.asarray(self.cell_size, dtype=np.float64), (2,)).copy()
        if not np.all(np.isfinite(cs)) or np.any(cs < MIN_POSITIVE):
            raise ValueError(f"TerrainBank.cell_size must be positive, got {self.cell_size!r}")
        org = check_array("TerrainBank", "origin", self.origin, shape=(2,))
        k = z.shape[0]
        names = [f"field_{i}" for i in range(k)] if self.names is None else [str(n) for n in self.names]
        if len(names) != k:
            raise ValueError(f"TerrainBank.names has {len(names)} entries for {k} fields")
        diff = np.zeros(k) if self.difficulty is None else check_array("TerrainBank", "difficulty",
                                                                       self.difficulty, shape=(k,))
        if np.any(diff < 0) or np.any(diff > 1):
            raise ValueError("TerrainBank.difficulty must lie in [0, 1]")
        for a in (z, cs, org, diff):
            a.setflags(write=False)
        set_field(self, "heights", z)
        set_field(self, "cell_size", cs)
        set_field(self, "origin", org)
        set_field(self, "names", tuple(names))
        set_field(self, "difficulty", diff)
        ny, nx = z.shape[1:]
        set_field(self, "bounds", Bounds(org[0], org[0] + (nx - 1) * cs[0], org[1], org[1] + (ny - 1) * cs[1]))
        set_field(self, "_cache", {})

    def __len__(self) -> int:
        return int(self.heights.shape[0])

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx) of every field."""
        return self.heights.shape[1:]  # type: ignore[no-any-return]

    def _padded(self, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray, int]:
        """Every padded field in one flat array, the 16 offsets of a cell, the stride of a field."""
        cache: dict = self.__dict__["_cache"]
        key = np.dtype(dtype).str
        if key not in cache:
            cache[key] = padded_fields(self.heights, dtype)
        return cache[key]  # type: ignore[no-any-return]

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def select(self, index: Any) -> BankView:
        """The view answering field ``index[b]`` for environment ``b`` (see :class:`BankView`)."""
        idx = np.asarray(index, dtype=np.int64).reshape(-1)
        if idx.size == 0 or idx.min() < 0 or idx.max() >= len(self):
            raise ValueError(f"TerrainBank.select: field indices must be in [0, {len(self)}), got {idx.tolist()}")
        return BankView(self, idx)

    def shifted(self, dx: float, dy: float) -> TerrainBank:
        """The same fields in a frame moved by (dx, dy) (see ``Terrain.shifted``)."""
        if dx == 0.0 and dy == 0.0:
            return self
        out = dataclasses.replace(self, origin=(self.origin[0] - dx, self.origin[1] - dy))
        out.__dict__["_cache"] = self.__dict__["_cache"]  # the same padded fields
        return out

    def pool(self, difficulty: float = 1.0, min_difficulty: float = 0.0) -> np.ndarray:
        """Indices of the fields of difficulty in [min_difficulty, difficulty].

        ``ValueError`` if no field lies in that range: before 0.9 the one field nearest
        it was drawn for every environment, whatever the seed, without a word."""
        d = self.difficulty
        pool = np.flatnonzero((d <= difficulty + 1e-12) & (d >= min_difficulty - 1e-12))
        if pool.size == 0:
            raise ValueError(f"no field of the terrain bank has a difficulty in [{min_difficulty!r}, {difficulty!r}] "
                             f"(its {len(d)} fields span {float(d.min())!r}-{float(d.max())!r}); every environment "
                             "would get the same field: choose a range that holds some")
        return pool  # type: ignore[no-any-return]

    def choose(self, rng: np.random.Generator, count: int, difficulty: float = 1.0,
               min_difficulty: float = 0.0) -> np.ndarray:
        """``count`` field indices drawn uniformly from :meth:`pool`."""
        pool = self.pool(difficulty, min_difficulty)
        return pool[rng.integers(pool.size, size=count)]  # type: ignore[no-any-return]


class BankView(Terrain):
    """A :class:`TerrainBank` bound to one field per environment: a query's leading axis
    runs over the environments (``x`` of shape (B, ...) with B = len(index)); a view of
    one environment answers any shape."""

    def __init__(self, bank: TerrainBank, index: np.ndarray):
        self.bank = bank
        self.index = index
        self.bounds = bank.bounds

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses (``_terrain_kernels``): every field, each
        environment starting at its own."""
        flat, _, stride = self.bank._padded(dtype)
        index = np.asarray(self.index, dtype=np.int64)
        start = index * stride if len(index) == batch else np.full(batch, int(index[0]) * stride, dtype=np.int64)
        return _terrain_kernels.grid_arrays(flat, self.bank.shape, self.bank.origin, self.bank.cell_size, start,
                                            dtype)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        _, _, stride = self.bank._padded(x.dtype)
        if len(self.index) == 1:
            start: np.ndarray = np.full(1, int(self.index[0]) * stride, dtype=np.int64)
        else:
            if x.ndim == 0 or x.shape[0] != len(self.index):
                raise ValueError(f"a bank view of {len(self.index)} environments needs queries whose first axis "
                                 f"is the environment, got shape {x.shape}")
            start = np.broadcast_to((np.asarray(self.index, dtype=np.int64) * stride).reshape(
                (-1,) + (1,) * (x.ndim - 1)), x.shape)
        ta = _terrain_kernels.compiled_terrain(self, 1, x.dtype)
        h, hx, hy = _terrain_kernels.points_at(ta, x, y, start)
        return h.reshape(x.shape), hx.reshape(x.shape), hy.reshape(x.shape)

    def for_env(self, b: int) -> Terrain:
        return BankView(self.bank, self.index[b:b + 1])

    def for_envs(self, start: int, stop: int) -> Terrain:
        if not 0 <= start < stop <= len(self.index):
            raise ValueError(f"a bank view of {len(self.index)} environments has no range [{start}, {stop})")
        return BankView(self.bank, self.index[start:stop])

    def shifted(self, dx: float, dy: float) -> Terrain:
        return BankView(self.bank.shifted(dx, dy), self.index)
