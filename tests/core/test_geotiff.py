"""GeoTIFF DEMs (``HeightmapTerrain.from_geotiff``, optional extra ``geo``)."""

import numpy as np
import pytest

from undulating_marl.core.terrain import HeightmapTerrain, make_terrain

rasterio = pytest.importorskip("rasterio")
from rasterio.transform import from_origin  # noqa: E402


def _write(path, z, crs="EPSG:32616", x0=500_000.0, top=4_000_000.0, cell=30.0, nodata=None, dtype="float32"):
    """A north-up GeoTIFF of ``z``: (rows, cols), or (bands, rows, cols) for several bands."""
    bands = z if z.ndim == 3 else z[None]
    with rasterio.open(path, "w", driver="GTiff", height=bands.shape[1], width=bands.shape[2], count=len(bands),
                       dtype=dtype, crs=crs, transform=from_origin(x0, top, cell, cell), nodata=nodata) as dst:
        dst.write(bands.astype(dtype))


def test_a_utm_geotiff_loads_north_up_at_its_map_coordinates(tmp_path):
    rows, cols = 40, 50
    z = np.add.outer(np.arange(rows)[::-1] * 2.0, np.arange(cols) * 1.0)  # file row 0 (north) is highest
    path = tmp_path / "dem.tif"
    _write(path, z)
    hm = HeightmapTerrain.from_geotiff(path)
    assert hm.shape == (rows, cols)
    np.testing.assert_allclose(hm.cell_size, (30.0, 30.0))
    # cell centres: x from 500,015; y from the south edge's centre up
    np.testing.assert_allclose(hm.origin, (500_015.0, 4_000_000.0 - 40 * 30.0 + 15.0))
    # north (top of the file) is +y: heights rise northwards, by 2 m a cell, and eastwards by 1 m
    _, hx, hy = hm.evaluate(np.array([500_700.0]), np.array([3_999_400.0]))
    assert hx[0] == pytest.approx(1.0 / 30.0, rel=1e-6) and hy[0] == pytest.approx(2.0 / 30.0, rel=1e-6)
    # scaled alike: the slopes stay; make_terrain takes the path
    small = make_terrain(str(path), {"scale": 0.1})
    np.testing.assert_allclose(small.cell_size, (3.0, 3.0))
    np.testing.assert_allclose(small.heights, hm.heights * 0.1)
    flat = HeightmapTerrain.from_geotiff(path, scale=0.1, vertical_scale=0.05)
    np.testing.assert_allclose(flat.heights, hm.heights * 0.05)


def test_bad_geotiffs_are_refused_by_name(tmp_path):
    z = np.ones((10, 10))
    geo = tmp_path / "degrees.tif"
    _write(geo, z, crs="EPSG:4326", x0=-84.0, top=36.7, cell=0.001)
    with pytest.raises(ValueError, match="geographic coordinates"):
        HeightmapTerrain.from_geotiff(geo)
    holes = tmp_path / "holes.tif"
    z2 = z.copy()
    z2[3, 4] = -9999.0
    _write(holes, z2, nodata=-9999.0)
    with pytest.raises(ValueError, match="1 nodata cell"):
        HeightmapTerrain.from_geotiff(holes)
    with pytest.raises(ValueError, match="GeoTIFF not found"):
        HeightmapTerrain.from_geotiff(tmp_path / "missing.tif")
    junk = tmp_path / "junk.tif"
    junk.write_bytes(b"not a tiff")
    with pytest.raises(ValueError, match="cannot be read as a raster"):
        HeightmapTerrain.from_geotiff(junk)
    with pytest.raises(ValueError, match="band"):
        HeightmapTerrain.from_geotiff(holes, band=2)


def test_a_raster_whose_columns_run_west_is_flipped_not_mirrored(tmp_path):
    """A negative x pixel size mirrored the terrain east-west and moved it by its width."""
    from affine import Affine

    rows, cols = 8, 12
    z = np.add.outer(np.zeros(rows), np.arange(cols) * 1.0)  # rises along the file's columns
    east = tmp_path / "east.tif"
    _write(east, z)
    west = tmp_path / "west.tif"  # the same ground, its columns stored from the east edge
    right = 500_000.0 + cols * 30.0
    with rasterio.open(west, "w", driver="GTiff", height=rows, width=cols, count=1, dtype="float32",
                       crs="EPSG:32616", transform=Affine(-30.0, 0, right, 0, -30.0, 4_000_000.0)) as dst:
        dst.write(z[:, ::-1].astype(np.float32), 1)
    a, b = HeightmapTerrain.from_geotiff(east), HeightmapTerrain.from_geotiff(west)
    np.testing.assert_allclose(b.origin, a.origin)
    np.testing.assert_array_equal(b.heights, a.heights)
    _, hx, _ = b.evaluate(np.array([500_200.0]), np.array([3_999_900.0]))
    assert hx[0] == pytest.approx(1.0 / 30.0, rel=1e-6)  # still rising to the east


def test_feet_huge_and_truncated_geotiffs_are_refused_by_name(tmp_path):
    z = np.ones((10, 10))
    feet = tmp_path / "feet.tif"
    _write(feet, z, crs="EPSG:2236", x0=500_000.0, top=1_000_000.0, cell=30.0)
    with pytest.raises(ValueError, match="US survey foot"):
        HeightmapTerrain.from_geotiff(feet)
    huge = tmp_path / "huge.tif"  # sparse: a small file that declares 60000 x 60000 cells
    with rasterio.open(huge, "w", driver="GTiff", height=60_000, width=60_000, count=1, dtype="float32",
                       crs="EPSG:32616", transform=from_origin(500_000.0, 4_000_000.0, 1.0, 1.0),
                       sparse_ok=True, tiled=True):
        pass
    assert huge.stat().st_size < 50_000_000
    with pytest.raises(ValueError, match="60000 x 60000 cells, more than"):
        HeightmapTerrain.from_geotiff(huge)
    good = tmp_path / "good.tif"
    _write(good, np.random.default_rng(0).normal(size=(200, 200)))
    cut = tmp_path / "cut.tif"
    data = good.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cut.tif"):
        HeightmapTerrain.from_geotiff(cut)


def test_geotiffs_without_georeferencing_a_ground_unit_or_real_heights_are_refused(tmp_path):
    import warnings

    z = np.ones((6, 6))
    geocentric = tmp_path / "ecef.tif"
    _write(geocentric, z, crs="EPSG:4978")
    with pytest.raises(ValueError, match="without a linear unit"):
        HeightmapTerrain.from_geotiff(geocentric)
    plain = tmp_path / "plain.tif"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # rasterio's NotGeoreferencedWarning
        with rasterio.open(plain, "w", driver="GTiff", height=6, width=6, count=1, dtype="float32") as dst:
            dst.write(z.astype(np.float32), 1)
        with pytest.raises(ValueError, match="no georeferencing"):
            HeightmapTerrain.from_geotiff(plain)
    cplx = tmp_path / "complex.tif"
    _write(cplx, z, dtype="complex64")
    with pytest.raises(ValueError, match="not real heights"):
        HeightmapTerrain.from_geotiff(cplx)
    two = tmp_path / "two.tif"
    _write(two, np.stack([z, z * 2]))
    assert HeightmapTerrain.from_geotiff(two, band=np.int64(2)).heights.max() == 2.0  # a numpy band index


def test_a_file_terrain_refuses_params_it_does_not_take(tmp_path):
    """A task's difficulty knobs on a GeoTIFF raised from_geotiff's raw TypeError."""
    path = tmp_path / "dem.tif"
    _write(path, np.ones((6, 6)))
    for params in ({"difficulty": 0.5}, {"bogus": 1}):
        with pytest.raises(ValueError, match="do not apply to a .tif file"):
            make_terrain(str(path), params)
    np.save(tmp_path / "z.npy", np.ones((4, 4)))
    with pytest.raises(ValueError, match="do not apply to a .npy file"):
        make_terrain(str(tmp_path / "z.npy"), {"scale": 2})
    assert make_terrain(str(path), {"scale": 0.5}).cell_size[0] == 15.0
