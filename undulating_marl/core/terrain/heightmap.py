"""The ``heightmap`` kind: any 2-D grid of heights (a DEM, a sampled terrain, a file),
interpolated bicubically (``interpolation.py``) and read from or written to files
(:mod:`~undulating_marl.core.terrain.io`)."""

from __future__ import annotations

import dataclasses
import os
from typing import Any

import numpy as np

from undulating_marl.core import _terrain_kernels
from undulating_marl.core._validation import (
    MAX_ABS,
    MAX_HEIGHT,
    MIN_POSITIVE,
    check_array,
    check_int,
    set_field,
)
from undulating_marl.core.terrain.base import Bounds, Terrain, _prepare, terrain_kind
from undulating_marl.core.terrain.interpolation import padded_fields
from undulating_marl.core.terrain.io import read_array, read_geotiff, write_npz

__all__ = ["HeightmapTerrain"]


@terrain_kind("heightmap")
@dataclasses.dataclass(frozen=True, eq=False)
class HeightmapTerrain(Terrain):
    """A gridded heightmap (any 2-D array, e.g. a DEM) with C1 bicubic interpolation.

    ``heights[j, i]`` is the height (m) at ``x = origin[0] + i * cell_size[0]``,
    ``y = origin[1] + j * cell_size[1]``; rows run along y. ``cell_size`` is a number
    or an (dx, dy) pair in metres. The grid needs at least 2 x 2 samples, finite values
    (NaN holes in a DEM must be filled first) and positive cell sizes. Interpolation
    is Catmull-Rom (cubic convolution): it reproduces the samples, and its gradient is
    continuous and is the exact derivative of the interpolated height. Queries outside
    the rectangle are evaluated at the nearest border point.
    """

    heights: Any = dataclasses.field(repr=False, default=None)
    cell_size: Any = 1.0
    origin: Any = (0.0, 0.0)
    bounds: Bounds = dataclasses.field(init=False)

    def __post_init__(self) -> None:
        if self.heights is None:
            raise ValueError("HeightmapTerrain.heights is required (a 2-D array)")
        try:
            z = np.array(self.heights, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError("HeightmapTerrain.heights must be a numeric 2-D array") from exc
        if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
            raise ValueError(
                f"HeightmapTerrain.heights must be 2-D with at least 2x2 samples, got shape {z.shape}"
            )
        if not np.all(np.isfinite(z)):
            bad = int(np.size(z) - np.count_nonzero(np.isfinite(z)))
            raise ValueError(
                f"HeightmapTerrain.heights has {bad} non-finite value(s) (NaN/inf); "
                "fill DEM holes before loading"
            )
        if float(np.max(np.abs(z))) > MAX_HEIGHT:
            raise ValueError(f"HeightmapTerrain.heights must lie within ±{MAX_HEIGHT:g} m, got a largest "
                             f"|height| of {float(np.max(np.abs(z))):g}")
        try:
            cs = np.broadcast_to(np.asarray(self.cell_size, dtype=np.float64), (2,)).copy()
        except (TypeError, ValueError) as exc:
            raise ValueError(f"HeightmapTerrain.cell_size must be a number or an (dx, dy) pair, "
                             f"got {self.cell_size!r}") from exc
        if not np.all(np.isfinite(cs)) or np.any(cs < MIN_POSITIVE) or np.any(cs > MAX_ABS):
            raise ValueError(f"HeightmapTerrain.cell_size must be in [{MIN_POSITIVE:g}, {MAX_ABS:g}] m, "
                             f"got {self.cell_size!r}")
        org = check_array("HeightmapTerrain", "origin", self.origin, shape=(2,))
        z.setflags(write=False)
        cs.setflags(write=False)
        set_field(self, "heights", z)
        set_field(self, "cell_size", cs)
        set_field(self, "origin", org)
        ny, nx = z.shape
        set_field(
            self,
            "bounds",
            Bounds(org[0], org[0] + (nx - 1) * cs[0], org[1], org[1] + (ny - 1) * cs[1]),
        )
        set_field(self, "_cache", {})

    @property
    def shape(self) -> tuple[int, int]:
        """Grid shape (ny, nx)."""
        return self.heights.shape  # type: ignore[no-any-return]

    def _padded(self, dtype: np.dtype) -> tuple[np.ndarray, np.ndarray]:
        """Flat padded grid in ``dtype`` and the 16 flat offsets of a cell's samples."""
        cache: dict = self.__dict__["_cache"]
        key = np.dtype(dtype).str
        if key not in cache:
            cache[key] = padded_fields(self.heights, dtype)[:2]
        return cache[key]  # type: ignore[no-any-return]

    def compiled_form(self, batch: int, dtype: np.dtype) -> Any:
        """The compiled form the step uses (``_terrain_kernels``)."""
        return _terrain_kernels.grid_arrays(self._padded(dtype)[0], self.shape, self.origin, self.cell_size,
                                            np.zeros(batch, dtype=np.int64), dtype)

    def evaluate(self, x: Any, y: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x, y = _prepare(x, y)
        ta = _terrain_kernels.compiled_terrain(self, 1, x.dtype)
        h, hx, hy = _terrain_kernels.points_at(ta, x, y, np.zeros(1, dtype=np.int64))
        return h.reshape(x.shape), hx.reshape(x.shape), hy.reshape(x.shape)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    def shifted(self, dx: float, dy: float) -> Terrain:
        if dx == 0.0 and dy == 0.0:
            return self
        return HeightmapTerrain(heights=self.heights, cell_size=self.cell_size,
                                origin=(self.origin[0] - dx, self.origin[1] - dy))

    @classmethod
    def from_terrain(
        cls, terrain: Terrain, nx: int, ny: int | None = None
    ) -> HeightmapTerrain:
        """Sample another terrain on an nx-by-ny grid over its bounds."""
        ny = nx if ny is None else ny
        check_int("HeightmapTerrain.from_terrain", "nx", nx, minimum=2)
        check_int("HeightmapTerrain.from_terrain", "ny", ny, minimum=2)
        b = terrain.bounds
        _, _, z = terrain.sample_grid(nx, ny)
        return cls(
            heights=z,
            cell_size=((b.xmax - b.xmin) / (nx - 1), (b.ymax - b.ymin) / (ny - 1)),
            origin=(b.xmin, b.ymin),
        )

    @classmethod
    def from_file(
        cls, path: str | os.PathLike, cell_size: Any = None, origin: Any = None
    ) -> HeightmapTerrain:
        """Load a ``.npy`` array, or a ``.npz`` with ``heights`` (and optionally
        ``cell_size`` and ``origin``). Arguments given here override the file's."""
        z, cs, org = read_array(path)
        return cls(
            heights=z,
            cell_size=cs if cell_size is None else cell_size,
            origin=org if origin is None else origin,
        )

    @classmethod
    def from_geotiff(cls, path: str | os.PathLike, band: int = 1, scale: float = 1.0,
                     vertical_scale: float | None = None) -> HeightmapTerrain:
        """Load a DEM from a GeoTIFF (optional extra ``geo``: ``pip install
        "undulating_marl[geo]"``, i.e. rasterio). The raster must be north-up (no
        rotation) in a projected CRS in metres (e.g. UTM); geographic degrees are refused,
        since a degree is not a length: reproject first (``gdalwarp -t_srs EPSG:326xx``).
        Rows run from the top (north) in the file; they are flipped so that ours run along
        +y; a raster whose columns run west (negative x pixel size) is flipped the same
        way, so ours run along +x. Nodata cells are refused, with their count: fill them
        first. A CRS whose unit is not the metre (US survey feet, say) is refused too: the
        heights' unit cannot be told from it, so reproject to a metre CRS. A raster
        without a CRS is read as metres. Rasters of more than :data:`~undulating_marl.core.terrain.io.MAX_GEOTIFF_CELLS`
        cells are refused before reading (crop or resample them first, e.g.
        ``gdal_translate -srcwin`` or ``-tr``), and a file that cannot be read whole
        (truncated, say) raises ``ValueError`` naming it.

        ``scale`` shrinks every axis alike (x, y and z: slopes are kept), for fitting a
        landscape to the robot: the map's coordinates are the file's times ``scale``
        (UTM metres x ``scale``; waypoints are given in these). ``vertical_scale``
        (default ``scale``) is the heights' factor *in place of* ``scale``, not on top of
        it: below ``scale`` it flattens the relief, above it exaggerates it, and
        ``vertical_scale=1`` keeps the file's heights whatever ``scale`` is. To cut a
        DEM into a bank of crops, see :func:`undulating_marl.core.splits.crops_of`."""
        z, cell_size, origin = read_geotiff(path, band, scale, vertical_scale)
        return cls(heights=z, cell_size=cell_size, origin=origin)

    def save(self, path: str | os.PathLike, overwrite: bool = False) -> None:
        """Write ``heights``, ``cell_size`` and ``origin`` to a ``.npz`` file.

        Refuses to replace an existing file unless ``overwrite=True``.
        """
        write_npz(path, self.heights, self.cell_size, self.origin, overwrite)


def _surface_slopes(hm: HeightmapTerrain) -> np.ndarray:
    """``|grad h|`` (m/m) of the interpolated surface on the grid refined twice (every node
    and every cell's edge and centre midpoints): between nodes the bicubic surface can be
    steeper than the nodes' central differences."""
    ny, nx = hm.shape
    xs = hm.origin[0] + np.arange(2 * nx - 1) * (0.5 * hm.cell_size[0])
    ys = hm.origin[1] + np.arange(2 * ny - 1) * (0.5 * hm.cell_size[1])
    gx, gy = np.meshgrid(xs, ys)
    _, hx, hy = hm.evaluate(gx, gy)
    return np.sqrt(hx * hx + hy * hy)
