"""The terrain interface: ``Bounds``, the ``Terrain`` base class, the float64
``ShiftedTerrain`` wrapper, ``local_frame``, and the registry of kinds
(``TERRAIN_KINDS``, filled by the ``@terrain_kind`` decorator). The package docstring
(:mod:`undulating_marl.core.terrain`) lists the kinds.
"""

from __future__ import annotations

import abc
import dataclasses
import inspect
from collections.abc import Callable
from typing import Any

import numpy as np

from undulating_marl.core._validation import MAX_HEIGHT, check_real, set_field

__all__ = ["Bounds", "DEFAULT_BOUNDS", "Terrain", "ShiftedTerrain", "local_frame", "TERRAIN_KINDS", "terrain_kind"]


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



class ShiftedTerrain(Terrain):
    """``base`` seen from a frame moved by ``offset`` (see :meth:`~undulating_marl.core.terrain.Terrain.shifted`):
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


#: Terrain kind name -> class (``terrain="name"`` with ``terrain_params`` its fields),
#: filled by :func:`~undulating_marl.core.terrain.terrain_kind`.
TERRAIN_KINDS: dict[str, type[Terrain]] = {}

def terrain_kind(name: str) -> Callable[[type[Terrain]], type[Terrain]]:
    """Class decorator: register a :class:`Terrain` subclass as the kind ``name``, so that
    ``terrain="name"`` (with ``terrain_params`` its fields) and ``make_terrain("name")``
    build it. A name already registered, or a class that is not a concrete
    :class:`Terrain`, raises at once."""
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"a terrain kind's name must be an identifier such as 'ridges', got {name!r}")

    def register(cls: type[Terrain]) -> type[Terrain]:
        if not (isinstance(cls, type) and issubclass(cls, Terrain)):
            raise TypeError(f"@terrain_kind({name!r}) registers Terrain subclasses, got {cls!r}")
        if inspect.isabstract(cls):
            missing = sorted(getattr(cls, "__abstractmethods__", ()))
            raise TypeError(f"@terrain_kind({name!r}): {cls.__name__} does not implement {missing}")
        if name in TERRAIN_KINDS:
            raise ValueError(f"terrain kind {name!r} is registered twice: by "
                             f"{TERRAIN_KINDS[name].__module__}.{TERRAIN_KINDS[name].__qualname__} and by "
                             f"{cls.__module__}.{cls.__qualname__}")
        TERRAIN_KINDS[name] = cls
        return cls

    return register
