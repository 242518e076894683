"""Heightmap files: ``.npy`` / ``.npz`` arrays and GeoTIFF DEMs read into heights, cell
size and origin, and ``.npz`` written back. :class:`~undulating_marl.core.terrain.HeightmapTerrain`'s
``from_file``, ``from_geotiff`` and ``save`` are the front doors; every unreadable,
truncated or ill-georeferenced file raises ``ValueError`` naming its path.
"""

from __future__ import annotations

import os
import zipfile
from typing import Any

import numpy as np

from undulating_marl.core._validation import check_int, check_positive

__all__ = ["MAX_GEOTIFF_CELLS", "read_array", "read_geotiff", "write_npz"]

#: The most cells :meth:`~undulating_marl.core.terrain.HeightmapTerrain.from_geotiff` reads
#: (25 M, 200 MB as float64): a larger raster is refused before a byte of it is read.
MAX_GEOTIFF_CELLS = 25_000_000


def read_array(path: str | os.PathLike) -> tuple[np.ndarray, Any, Any]:
    """``(heights, cell_size, origin)`` of a ``.npy`` array (cell 1 m, origin (0, 0)) or of
    a ``.npz`` with ``heights`` and optionally ``cell_size`` and ``origin``."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise ValueError(f"heightmap file not found: {path!r}")
    if not os.path.isfile(path):
        raise ValueError(f"heightmap path {path!r} is a folder, not a .npy/.npz file")
    if not path.endswith((".npy", ".npz")):
        raise ValueError(f"heightmap file must be .npy or .npz, got {path!r}")
    if os.path.getsize(path) == 0:
        raise ValueError(f"heightmap file {path!r} is empty")
    try:
        if path.endswith(".npz"):
            with np.load(path, allow_pickle=False) as data:
                if "heights" not in data:
                    raise ValueError(
                        f"{path!r} has no 'heights' array (found {sorted(data.files)})"
                    )
                z = data["heights"]
                cs = data["cell_size"] if "cell_size" in data else 1.0
                org = data["origin"] if "origin" in data else (0.0, 0.0)
        else:
            z = np.load(path, allow_pickle=False)
            cs, org = 1.0, (0.0, 0.0)
    except ValueError as exc:
        if str(exc).startswith(repr(path)):
            raise
        raise ValueError(f"heightmap file {path!r} cannot be read (truncated, not a numpy file, or holding "
                         f"Python objects): {exc}") from exc
    except (OSError, EOFError, zipfile.BadZipFile, KeyError) as exc:
        raise ValueError(f"heightmap file {path!r} cannot be read (truncated or not a numpy file): "
                         f"{type(exc).__name__}: {exc}") from exc
    if not isinstance(z, np.ndarray) or z.dtype.kind not in "biuf":
        raise ValueError(f"heightmap file {path!r} holds a {getattr(z, 'dtype', type(z))} array, "
                         "not numbers")
    return z, cs, org


def read_geotiff(path: str | os.PathLike, band: int = 1, scale: float = 1.0,
                 vertical_scale: float | None = None) -> tuple[np.ndarray, tuple[float, float], tuple[float, float]]:
    """``(heights, cell_size, origin)`` of band ``band`` of a GeoTIFF DEM, rows flipped to
    run along +y and columns along +x, scaled and checked as
    :meth:`~undulating_marl.core.terrain.HeightmapTerrain.from_geotiff` says."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ValueError(f"GeoTIFF not found: {path!r}")
    try:
        import rasterio
    except ImportError as exc:
        raise ImportError("reading GeoTIFFs needs rasterio: pip install 'undulating_marl[geo]'") from exc
    scale = check_positive("HeightmapTerrain.from_geotiff", "scale", scale)
    vs = scale if vertical_scale is None else check_positive("HeightmapTerrain.from_geotiff",
                                                              "vertical_scale", vertical_scale)
    try:
        src = rasterio.open(path)
    except Exception as exc:  # rasterio raises its own RasterioIOError for non-rasters
        raise ValueError(f"{path!r} cannot be read as a raster: {exc}") from exc
    with src:
        band = check_int("HeightmapTerrain.from_geotiff", "band", band, minimum=1, maximum=src.count)
        t = src.transform
        if np.dtype(src.dtypes[band - 1]).kind not in "iuf":
            raise ValueError(f"{path!r}: band {band} holds {src.dtypes[band - 1]} values, not real heights")
        if src.crs is None and t.is_identity:
            raise ValueError(f"{path!r} has no georeferencing (no CRS and no geotransform), so neither its "
                             "cell size nor its orientation is known; georeference it first, or load the array "
                             "with HeightmapTerrain(heights=..., cell_size=...)")
        if t.b != 0 or t.d != 0:
            raise ValueError(f"{path!r} is rotated (transform {tuple(t)[:6]}); warp it north-up first")
        if src.crs is not None and src.crs.is_geographic:
            raise ValueError(f"{path!r} is in geographic coordinates ({src.crs}): cells are degrees, not "
                             "metres; reproject it to a projected CRS (e.g. UTM) first")
        if src.crs is not None:
            try:
                unit, factor = src.crs.linear_units_factor
            except Exception as exc:  # rasterio's CRSError: a geocentric or engineering CRS
                raise ValueError(f"{path!r} is in a CRS without a linear unit on the ground ({src.crs}): "
                                 "reproject it to a projected metre CRS (e.g. UTM) first") from exc
            if abs(factor - 1.0) > 1e-12:
                raise ValueError(f"{path!r} is in a CRS whose unit is the {unit} ({src.crs}), not the metre; "
                                 "reproject it to a metre CRS (e.g. UTM, gdalwarp -t_srs EPSG:326xx) and "
                                 "convert its heights to metres first")
        if src.width * src.height > MAX_GEOTIFF_CELLS:
            raise ValueError(f"{path!r} declares {src.width} x {src.height} cells, more than "
                             f"{MAX_GEOTIFF_CELLS:,}; crop or resample it first (gdal_translate -srcwin or -tr)")
        try:
            z = src.read(band, masked=True)
        except Exception as exc:  # rasterio's RasterioIOError, for a truncated or damaged file
            raise ValueError(f"{path!r} cannot be read whole (truncated or damaged?): {exc}") from exc
    holes = int(np.ma.count_masked(z))
    if holes:
        raise ValueError(f"{path!r} has {holes} nodata cell(s) in band {band}; fill DEM holes before loading")
    z = np.asarray(np.ma.getdata(z), dtype=np.float64)
    dx, dy = abs(t.a), abs(t.e)
    if t.a < 0:  # the file's first column is its east edge: ours runs along +x
        z = z[:, ::-1]
        x0 = t.c + (z.shape[1] - 0.5) * t.a
    else:
        x0 = t.c + 0.5 * t.a  # cell centres
    if t.e < 0:  # the file's first row is its top (north) edge: ours runs along +y
        z = z[::-1]
        y0 = t.f + (z.shape[0] - 0.5) * t.e
    else:
        y0 = t.f + 0.5 * t.e
    return z * vs, (dx * scale, dy * scale), (x0 * scale, y0 * scale)


def write_npz(path: str | os.PathLike, heights: np.ndarray, cell_size: Any, origin: Any,
              overwrite: bool = False) -> None:
    """Write ``heights``, ``cell_size`` and ``origin`` to a ``.npz`` file; an existing file
    is replaced only with ``overwrite=True``."""
    path = os.fspath(path)
    if not path.endswith(".npz"):
        raise ValueError(f"heightmap save path must end in .npz, got {path!r}")
    if os.path.exists(path) and not overwrite:
        raise ValueError(f"{path!r} exists; pass overwrite=True to replace it")
    np.savez(path, heights=heights, cell_size=cell_size, origin=origin)
