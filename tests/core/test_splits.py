"""splits.crops_of: a user's DEM cut into a bank of crops by the rules of the real split;
and a mission's waypoints are refused off the map."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core.splits import REAL_MAX_SLOPE, crops_of, fingerprint, split_bank
from undulating_marl.core.terrain import HeightmapTerrain, _surface_slopes


def _ridges(rows=100, cols=130, cell=30.0, amp=400.0):
    y, x = np.mgrid[0:rows, 0:cols] * cell
    return amp * np.sin(x / 300.0) * np.cos(y / 500.0)


def _p99(bank, k):
    f = HeightmapTerrain(heights=bank.heights[k], cell_size=bank.cell_size)
    return float(np.degrees(np.arctan(np.percentile(_surface_slopes(f), 99.0))))


def test_the_real_split_is_crops_of_its_dem():
    from undulating_marl.core.splits import _dem

    z, dx, dy, lat = _dem()
    cell = (dx * 111_320.0 * np.cos(np.radians(lat)), dy * 111_320.0)
    bank = crops_of(z, cell, name="real")
    real = split_bank("real")
    assert fingerprint(bank) == fingerprint(real) and bank.names == real.names


def test_crops_fit_the_square_keep_gentle_slopes_and_flatten_steep_ones():
    z = _ridges()
    bank = crops_of(z, 30.0, crop=48)
    assert len(bank) == 2 * 2 and bank.names[0].startswith("crop_r0c0_flat")
    b = bank.bounds
    assert b.xmax - b.xmin == pytest.approx(200.0) and b.center == pytest.approx((0.0, 0.0))
    for k in range(len(bank)):
        assert _p99(bank, k) <= REAL_MAX_SLOPE + 1e-6
        assert bank.heights[k].mean() == pytest.approx(0.0, abs=1e-3)
    gentle = crops_of(_ridges(amp=20.0), 30.0, crop=48, max_slope=30.0)
    raw = HeightmapTerrain(heights=_ridges(amp=20.0)[:48, :48], cell_size=30.0)
    want = float(np.degrees(np.arctan(np.percentile(_surface_slopes(raw), 99.0))))
    assert _p99(gentle, 0) == pytest.approx(want, rel=1e-4)  # every axis scaled alike: slopes kept
    assert "_flat1.00" in gentle.names[0]
    assert gentle.difficulty[0] == pytest.approx(want / 26.6, rel=1e-4)


def test_a_bank_of_crops_runs_as_a_terrain_and_under_a_task(tmp_path):
    bank = crops_of(_ridges(), (30.0, 30.0), crop=48)
    env = um.parallel_env(terrain=bank, max_cycles=5)
    env.reset(seed=0)
    from undulating_marl.envs.tasks import make_task

    env = make_task("gather_steep", "real", terrain=bank, max_cycles=5)
    _, infos = env.reset(seed=0, options={"field": 3})
    assert infos["robot_1"]["field"] == 3
    np.save(tmp_path / "dem.npy", _ridges().astype(np.float32))
    from_file = crops_of(HeightmapTerrain.from_file(tmp_path / "dem.npy", cell_size=30.0))
    assert len(from_file) == 4


def test_crops_of_reads_paths_with_their_cells(tmp_path):
    z = _ridges().astype(np.float32)
    np.save(tmp_path / "dem.npy", z)
    np.savez(tmp_path / "dem.npz", heights=z, cell_size=30.0)
    want = fingerprint(crops_of(z.astype(np.float64), 30.0))
    assert fingerprint(crops_of(tmp_path / "dem.npy", 30.0)) == want
    assert fingerprint(crops_of(str(tmp_path / "dem.npz"))) == want
    with pytest.raises(ValueError, match="holds no cell size: give cell_size"):
        crops_of(tmp_path / "dem.npy")
    rasterio = pytest.importorskip("rasterio")
    from rasterio.transform import from_origin

    with rasterio.open(tmp_path / "dem.tif", "w", driver="GTiff", height=z.shape[0], width=z.shape[1], count=1,
                       dtype="float32", crs="EPSG:32617", transform=from_origin(5e5, 4e6, 30.0, 30.0)) as dst:
        dst.write(z[::-1], 1)  # a GeoTIFF's rows run north to south
    assert fingerprint(crops_of(tmp_path / "dem.tif")) == want
    with pytest.raises(ValueError, match="a GeoTIFF carries its own cell size"):
        crops_of(tmp_path / "dem.tif", 30.0)


@pytest.mark.parametrize("cell", [(30.0, 20.0, 10.0), "abc", True, [[1.0, 2.0]], (30.0, float("nan")), (0.0, 1.0)])
def test_a_bad_cell_size_is_refused_by_name(cell):
    with pytest.raises(ValueError, match="cell_size"):
        crops_of(_ridges(), cell)


@pytest.mark.parametrize("args, kwargs, message", [
    ((_ridges(),), {}, "needs cell_size"),
    ((np.zeros(50), 1.0), {}, "2-D array"),
    ((np.full((50, 50), np.nan), 1.0), {}, "NaN"),
    ((np.zeros((20, 60)), 1.0), {}, "smaller than one crop"),
    ((np.zeros((50, 50)), -1.0), {}, "cell_size"),
    ((np.zeros((50, 50)), 1.0), {"max_slope": 0.0}, "max_slope"),
    ((np.zeros((50, 50)), 1.0), {"crop": 2}, "crop"),
    ((np.zeros((50, 50)), 1.0), {"side": float("inf")}, "side"),
])
def test_bad_input_is_refused_by_name(args, kwargs, message):
    with pytest.raises(ValueError, match=message):
        crops_of(*args, **kwargs)
    with pytest.raises(ValueError, match="carries its own cell size"):
        crops_of(HeightmapTerrain(heights=np.zeros((50, 50)), cell_size=1.0), 2.0)


def test_a_mission_waypoint_off_the_map_is_refused_naming_it():
    utm = [[740_000.0, 4_030_000.0], [740_050.0, 4_030_000.0]]
    with pytest.raises(ValueError, match=r"waypoint 0 of waypoints at \(740000, 4\.03e\+06\) lies off the map"):
        um.parallel_env(kind="mission", waypoints=utm)
    um.parallel_env(kind="gathering", waypoints=utm)  # gathering follows no waypoint
    um.parallel_env(kind="mission", waypoints=[[30.0, 0.0], [0.0, 30.0]])
    small = HeightmapTerrain(heights=np.zeros((11, 11)), cell_size=3.0, origin=(500.0, 500.0))
    with pytest.raises(ValueError, match="the default route"):
        um.parallel_env(kind="mission", terrain=small)
