"""Terrain kinds: gradients against finite differences, heightmap fidelity, errors; the
registry of kinds and the package's names."""

import dataclasses
import pickle
import re

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import terrain as terrain_pkg
from undulating_marl.core.terrain import (
    DEFAULT_BOUNDS,
    TERRAIN_KINDS,
    Bounds,
    FlatTerrain,
    GaussianHillsTerrain,
    HeightmapTerrain,
    ProceduralTerrain,
    SinusoidalTerrain,
    SlopeTerrain,
    TerracesTerrain,
    Terrain,
    make_terrain,
    terrain_kind,
)

ANALYTIC = [
    FlatTerrain(height0=2.0),
    SlopeTerrain(slope_x=0.3, slope_y=-0.1),
    GaussianHillsTerrain(),
    GaussianHillsTerrain.random(seed=3),
    SinusoidalTerrain(),
    TerracesTerrain(direction=0.7, offset=3.0),
]
ALL = ANALYTIC + [ProceduralTerrain(seed=5), HeightmapTerrain.from_terrain(GaussianHillsTerrain(), 65)]


def _points(terrain, n=400, seed=0):
    b = terrain.bounds
    rng = np.random.default_rng(seed)
    # stay a little inside, so central differences do not straddle the border
    x = rng.uniform(b.xmin + 1, b.xmax - 1, n)
    y = rng.uniform(b.ymin + 1, b.ymax - 1, n)
    return x, y


@pytest.mark.parametrize("terrain", ALL, ids=lambda t: type(t).__name__)
def test_gradient_matches_finite_differences(terrain):
    x, y = _points(terrain)
    eps = 1e-5
    fd_x = (terrain.height(x + eps, y) - terrain.height(x - eps, y)) / (2 * eps)
    fd_y = (terrain.height(x, y + eps) - terrain.height(x, y - eps)) / (2 * eps)
    g = terrain.gradient(x, y)
    np.testing.assert_allclose(g[:, 0], fd_x, atol=1e-6)
    np.testing.assert_allclose(g[:, 1], fd_y, atol=1e-6)


@pytest.mark.parametrize("terrain", ALL, ids=lambda t: type(t).__name__)
def test_normal_is_unit_and_orthogonal_to_surface(terrain):
    x, y = _points(terrain, 50)
    n = terrain.normal(x, y)
    g = terrain.gradient(x, y)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-12)
    # tangent along x is (1, 0, h_x): orthogonal to n
    np.testing.assert_allclose(n[:, 0] + n[:, 2] * g[:, 0], 0.0, atol=1e-12)
    assert np.all(n[:, 2] > 0)


@pytest.mark.parametrize("terrain", ALL, ids=lambda t: type(t).__name__)
def test_float32_in_float32_out_and_any_shape(terrain):
    x = np.zeros((3, 4), dtype=np.float32)
    h, hx, hy = terrain.evaluate(x, x + 1)
    assert h.shape == hx.shape == hy.shape == (3, 4)
    assert h.dtype == hx.dtype == hy.dtype == np.float32


def test_heightmap_reproduces_analytic_field():
    # 2.5 m cells over features of 18+ m: bicubic error stated as 2 cm in height,
    # 0.005 in gradient.
    field = GaussianHillsTerrain()
    hm = HeightmapTerrain.from_terrain(field, 81)
    x, y = _points(field, 2000, seed=1)
    assert np.max(np.abs(hm.height(x, y) - field.height(x, y))) < 0.02
    assert np.max(np.abs(hm.gradient(x, y) - field.gradient(x, y))) < 5e-3


def test_heightmap_interpolates_its_samples_and_gradient_is_continuous():
    z = np.random.default_rng(0).normal(size=(6, 7))
    hm = HeightmapTerrain(z, cell_size=(2.0, 3.0), origin=(-1.0, 4.0))
    xs = -1.0 + 2.0 * np.arange(7)
    ys = 4.0 + 3.0 * np.arange(6)
    gx, gy = np.meshgrid(xs, ys)
    np.testing.assert_allclose(hm.height(gx, gy), z, atol=1e-12)
    # across a cell border the gradient has no jump (C1)
    e = 1e-7
    for xb in xs[1:-1]:
        left = hm.gradient(np.array([xb - e]), np.array([9.5]))
        right = hm.gradient(np.array([xb + e]), np.array([9.5]))
        np.testing.assert_allclose(left, right, atol=1e-5)
    assert hm.bounds == Bounds(-1.0, 11.0, 4.0, 19.0)


def test_heightmap_refuses_bad_input():
    with pytest.raises(ValueError, match="non-finite"):
        HeightmapTerrain(np.array([[0.0, np.nan], [1.0, 2.0]]))
    with pytest.raises(ValueError, match="cell_size"):
        HeightmapTerrain(np.zeros((3, 3)), cell_size=0.0)
    with pytest.raises(ValueError, match="cell_size"):
        HeightmapTerrain(np.zeros((3, 3)), cell_size=(1.0, -2.0))
    with pytest.raises(ValueError, match="2-D"):
        HeightmapTerrain(np.zeros(5))


def test_heightmap_files_roundtrip_and_never_overwrite(tmp_path):
    hm = HeightmapTerrain(np.arange(12.0).reshape(3, 4), cell_size=(2.0, 0.5), origin=(1.0, 2.0))
    path = tmp_path / "dem.npz"
    hm.save(path)
    with pytest.raises(ValueError, match="exists"):
        hm.save(path)
    back = HeightmapTerrain.from_file(path)
    np.testing.assert_array_equal(back.heights, hm.heights)
    assert back.bounds == hm.bounds
    np.save(tmp_path / "z.npy", hm.heights)
    t = make_terrain(str(tmp_path / "z.npy"), {"cell_size": 2.0})
    assert t.bounds.xmax == 6.0
    with pytest.raises(ValueError, match="not found"):
        HeightmapTerrain.from_file(tmp_path / "missing.npz")


def test_procedural_is_reproducible_and_seed_dependent():
    a = ProceduralTerrain(seed=7, amplitude=5.0)
    b = ProceduralTerrain(seed=7, amplitude=5.0)
    c = ProceduralTerrain(seed=8, amplitude=5.0)
    x, y = _points(a, 100)
    np.testing.assert_array_equal(a.height(x, y), b.height(x, y))
    assert not np.allclose(a.height(x, y), c.height(x, y))
    assert np.max(np.abs(a.heightmap.heights)) == pytest.approx(5.0)
    rough = ProceduralTerrain(seed=7, amplitude=5.0, roughness=1.0)
    # more roughness, more small-scale slope
    assert np.abs(rough.gradient(x, y)).mean() > np.abs(a.gradient(x, y)).mean()


@pytest.mark.parametrize("terrain", ALL, ids=lambda t: type(t).__name__)
def test_terrains_pickle(terrain):
    back = pickle.loads(pickle.dumps(terrain))
    x, y = _points(terrain, 20)
    np.testing.assert_array_equal(back.height(x, y), terrain.height(x, y))


def test_make_terrain_refuses_unknown_kind_and_setting():
    with pytest.raises(ValueError, match="unknown terrain kind"):
        make_terrain("mountains")
    with pytest.raises(ValueError, match="amplitde"):
        make_terrain("sinusoid", {"amplitde": 3.0})
    with pytest.raises(ValueError, match="wavelength_x"):
        make_terrain("sinusoid", {"wavelength_x": -1.0})
    with pytest.raises(ValueError, match="Bounds.xmax"):
        FlatTerrain(bounds=(5.0, 1.0, 0.0, 1.0))
    assert isinstance(make_terrain(np.zeros((4, 4))), HeightmapTerrain)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_hills_routes_agree_bit_for_bit(dtype):
    # Few points take the all-hills array route, many the per-hill loop; a point's
    # value must not depend on how many others are queried with it.
    t = GaussianHillsTerrain.random(seed=3, n_hills=14)
    rng = np.random.default_rng(0)
    x = rng.uniform(-100, 100, 5000).astype(dtype)
    y = rng.uniform(-100, 100, 5000).astype(dtype)
    many = t.evaluate(x, y)
    few = [t.evaluate(x[i:i + 10], y[i:i + 10]) for i in range(0, 5000, 10)]
    for k in range(3):
        np.testing.assert_array_equal(many[k], np.concatenate([f[k] for f in few]))
        assert many[k].dtype == dtype


def test_broken_heightmap_files_raise_valueerror_naming_the_path(tmp_path):
    z = np.zeros((6, 5))
    np.save(tmp_path / "ok.npy", z)
    raw = (tmp_path / "ok.npy").read_bytes()
    (tmp_path / "header_cut.npy").write_bytes(raw[:60])
    (tmp_path / "data_cut.npy").write_bytes(raw[:-40])
    (tmp_path / "empty.npy").write_bytes(b"")
    np.savez(tmp_path / "ok.npz", heights=z)
    zraw = (tmp_path / "ok.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(zraw[: len(zraw) // 2])
    (tmp_path / "folder.npz").mkdir()
    for name in ("header_cut.npy", "data_cut.npy", "empty.npy", "cut.npz", "folder.npz"):
        path = str(tmp_path / name)
        with pytest.raises(ValueError) as info:
            HeightmapTerrain.from_file(path)
        assert path in str(info.value), name
    with pytest.raises(ValueError, match="folder"):
        make_terrain(str(tmp_path / "folder.npz"))
    assert HeightmapTerrain.from_file(tmp_path / "ok.npz").shape == (6, 5)


def test_default_procedural_field_is_drivable_for_the_default_robot():
    from undulating_marl.core.robot import RobotConfig, tipping_angles

    tip = np.degrees(min(tipping_angles(RobotConfig()).values()))
    medians, worst = [], 0.0
    for seed in range(200):
        t = ProceduralTerrain(seed=seed)
        assert t.slope_percentile(99) == pytest.approx(10.0, abs=1e-6)
        medians.append(t.slope_percentile(50))
        worst = max(worst, t.max_slope_deg)
    # the numbers the ProceduralTerrain docstring and the README give
    assert np.median(medians) == pytest.approx(3.9, abs=0.05)
    assert worst == pytest.approx(19.1, abs=0.05)
    assert worst < tip - 7.0  # 26.6 degrees nose down for the default robot
    # nodes and midpoints find the steepest points: 20,000 random points are no steeper
    t = ProceduralTerrain(seed=7)
    x, y = _points(t, 20_000)
    _, hx, hy = t.evaluate(x, y)
    assert np.degrees(np.arctan(np.hypot(hx, hy).max())) < t.max_slope_deg + 0.5


def test_steep_fields_are_a_deliberate_choice():
    assert ProceduralTerrain(seed=1, steepness=30.0).slope_percentile(99) == pytest.approx(30.0, abs=1e-6)
    old = ProceduralTerrain(seed=1, amplitude=6.0)  # the v0 default
    assert np.abs(old.heightmap.heights).max() == pytest.approx(6.0)
    assert old.slope_percentile(99) > 26.6
    with pytest.raises(ValueError, match="amplitude or steepness, not both"):
        ProceduralTerrain(amplitude=3.0, steepness=10.0)
    with pytest.raises(ValueError, match="steepness"):
        ProceduralTerrain(steepness=85.0)


@pytest.mark.parametrize("terrain", ALL + [GaussianHillsTerrain(bounds=(4e5, 4.002e5, 5e6, 5.0002e6))],
                         ids=lambda t: type(t).__name__)
def test_shifted_terrain_is_the_same_ground(terrain):
    from undulating_marl.core.terrain import local_frame

    dx, dy = 123.25, -47.5
    moved = terrain.shifted(dx, dy)
    x, y = _points(moved)
    want = terrain.evaluate(x + dx, y + dy)
    got = moved.evaluate(x, y)
    for w, g in zip(want, got, strict=True):
        np.testing.assert_allclose(g, w, rtol=1e-9, atol=1e-9)
    local, origin = local_frame(terrain)
    assert local.bounds.center == pytest.approx((0.0, 0.0), abs=1e-6)
    assert origin == pytest.approx(terrain.bounds.center)


def test_shifted_user_terrain_keeps_float32_precision_far_from_the_origin():
    from undulating_marl.core.terrain import ShiftedTerrain, Terrain

    class Ramp(Terrain):
        bounds = Bounds(5e5, 5e5 + 200, 4.5e6, 4.5e6 + 200)

        def evaluate(self, x, y):
            x = np.asarray(x, dtype=np.float64)
            return np.sin((x - 5e5) * 0.3), 0.3 * np.cos((x - 5e5) * 0.3), np.zeros_like(x)

    local = Ramp().shifted(5e5 + 100, 4.5e6 + 100)
    assert isinstance(local, ShiftedTerrain)
    x = np.float32([-99.9, 0.123, 57.3])
    h, _, _ = local.evaluate(x, np.zeros(3, np.float32))
    assert h.dtype == np.float32
    np.testing.assert_allclose(h, np.sin((x.astype(np.float64) + 100) * 0.3), atol=1e-6)


@pytest.mark.parametrize("kind, params, field", [
    ("hills", {"heights": (1e39, 1.0, 1.0)}, "heights"),
    ("hills", {"widths": (1e-30, 1.0, 1.0)}, "widths"),
    ("slope", {"slope_x": 1e39}, "slope_x"),
    ("sinusoid", {"wavelength_x": 1e-40}, "wavelength_x"),
    ("flat", {"bounds": (-1e39, 1e39, -1, 1)}, "xmin"),
    ("procedural", {"resolution": 1_000_000}, "resolution"),
    ("procedural", {"amplitude": 1e20}, "amplitude"),
    ("procedural", {"feature_size": 1e-30}, "feature_size"),
    ("heightmap", {"heights": np.full((3, 3), 1e30)}, "heights"),
    ("heightmap", {"heights": np.zeros((3, 3)), "cell_size": 1e-30}, "cell_size"),
])
def test_extreme_terrain_parameters_are_refused_by_name(kind, params, field):
    with pytest.raises(ValueError, match=field):
        make_terrain(kind, params)


def test_terraces_have_flat_benches_smooth_risers_and_the_stated_slope():
    t = TerracesTerrain(step_height=2.0, step_length=10.0, riser_fraction=0.5)
    u = np.linspace(-50, 50, 20001)
    h, hx, hy = t.evaluate(u, np.zeros_like(u))
    assert np.all(np.diff(h) >= -1e-12)  # rises monotonically along its direction
    assert np.degrees(np.arctan(np.abs(hx).max())) == pytest.approx(t.max_slope_deg, abs=0.01)
    assert t.max_slope_deg == pytest.approx(np.degrees(np.arctan(0.6)))
    bench = (np.mod(u, 10.0) > 0.5) & (np.mod(u, 10.0) < 4.5)
    assert np.all(hx[bench] == 0.0) and np.all(hy == 0.0)
    assert h[-1] - h[0] == pytest.approx(20.0)  # ten steps of 2 m over 100 m
    assert np.abs(np.diff(hx)).max() < 0.01  # C1: the gradient has no jumps
    assert TerracesTerrain().max_slope_deg == pytest.approx(15.7, abs=0.05)
    assert isinstance(make_terrain("terraces", {"direction": 1.0}), TerracesTerrain)
    with pytest.raises(ValueError, match="riser_fraction"):
        TerracesTerrain(riser_fraction=0.0)


@pytest.mark.parametrize("params,message", [
    ({"step_length": 1e-9, "step_height": 1e5}, "risers 4e-10 m wide"),  # heights reached ±5e15 m, tilt 0
    ({"step_length": 0.05, "step_height": 0.5}, "risers 0.02 m wide"),  # a zero gradient at sample points
    ({"step_length": 20.0, "riser_fraction": 0.01}, "risers 0.2 m wide"),
    ({"step_height": 1e5}, "heights over its bounds reach"),
])
def test_terraces_finer_than_a_robot_or_beyond_the_height_bound_are_refused(params, message):
    with pytest.raises(ValueError, match=message):
        TerracesTerrain(**params)
    TerracesTerrain(step_length=2.5, riser_fraction=0.4)  # a 1 m riser: the finest accepted


@pytest.mark.parametrize("kind,params", [
    ("flat", {"height0": 2e5}),
    ("slope", {"slope_x": 2e3}),  # 2,000 m/m over the default 200 m square
    ("sinusoid", {"amplitude": -1.5e5}),
    ("hills", {"heights": (6e4, 6e4, 1.0)}),
    ("terraces", {"height0": 99_999.0}),
])
def test_every_kind_is_held_to_the_height_bound(kind, params):
    with pytest.raises(ValueError, match=r"heights over its bounds reach .* beyond the ±100000 m"):
        make_terrain(kind, params)


BUILT_IN_KINDS = {"flat": FlatTerrain, "slope": SlopeTerrain, "hills": GaussianHillsTerrain,
                  "sinusoid": SinusoidalTerrain, "heightmap": HeightmapTerrain, "procedural": ProceduralTerrain,
                  "terraces": TerracesTerrain}


def test_every_built_in_kind_is_registered_and_built_by_its_name():
    assert {name: TERRAIN_KINDS[name] for name in BUILT_IN_KINDS} == BUILT_IN_KINDS
    for name, cls in BUILT_IN_KINDS.items():
        params = {"heights": np.zeros((3, 3))} if name == "heightmap" else {}
        t = make_terrain(name, params)
        assert type(t) is cls
        assert type(pickle.loads(pickle.dumps(t))) is cls
        assert type(um.EnvConfig(terrain=name, terrain_params=params).build_terrain(seed=0)) is cls


def test_the_former_modules_names_still_import_from_the_package():
    # terrain.py became a package: what was imported from it still is
    names = ["Bounds", "Terrain", "FlatTerrain", "SlopeTerrain", "GaussianHillsTerrain", "SinusoidalTerrain",
             "HeightmapTerrain", "ProceduralTerrain", "TerracesTerrain", "ShiftedTerrain", "local_frame", "bicubic",
             "TERRAIN_KINDS", "make_terrain", "DEFAULT_BOUNDS", "MAX_GEOTIFF_CELLS", "DEFAULT_STEEPNESS_DEG",
             "MIN_TERRACE_RISER", "_prepare", "_pad_linear", "_surface_slopes"]
    missing = [n for n in names if not hasattr(terrain_pkg, n)]
    assert not missing
    assert set(terrain_pkg.__all__) <= set(dir(terrain_pkg))
    # a terrain pickled by 0.10 names its class in the former module
    t = TerracesTerrain(direction=0.7)
    old = re.sub(rb"undulating_marl\.core\.terrain\.\w+\n", b"undulating_marl.core.terrain\n", pickle.dumps(t, protocol=0))
    assert b"terrain.terraces" not in old and b"terrain.base" not in old
    assert pickle.loads(old) == t


@dataclasses.dataclass(frozen=True)
class Ridges(Terrain):
    """A user kind: h = a sin(2 pi x / wavelength), ridges running north-south."""

    amplitude: float = 2.0
    wavelength: float = 40.0
    bounds: Bounds = DEFAULT_BOUNDS

    def evaluate(self, x, y):
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        k = 2 * np.pi / self.wavelength
        return self.amplitude * np.sin(k * x), self.amplitude * k * np.cos(k * x), np.zeros_like(x)


@pytest.fixture
def ridges_kind():
    """``Ridges`` registered as the kind ``test_ridges`` for one test."""
    assert "test_ridges" not in TERRAIN_KINDS
    terrain_kind("test_ridges")(Ridges)
    yield Ridges
    del TERRAIN_KINDS["test_ridges"]


def test_a_kind_of_your_own_registers_with_the_decorator(ridges_kind):
    t = make_terrain("test_ridges", {"amplitude": 1.5})
    assert t == Ridges(amplitude=1.5)
    assert pickle.loads(pickle.dumps(t)) == t
    with pytest.raises(ValueError, match="wavelngth"):
        make_terrain("test_ridges", {"wavelngth": 3.0})
    env = um.parallel_env(terrain="test_ridges", terrain_params={"amplitude": 1.5}, max_cycles=5)
    env.reset(seed=0)
    assert env.world.terrain == t
    pos = env.world.robots.pos[0]
    np.testing.assert_allclose(env.world.robots.z[0], t.height(pos[:, 0], pos[:, 1]), atol=1e-4)


def test_registering_a_kind_twice_or_a_class_that_is_no_terrain_is_refused(ridges_kind):
    with pytest.raises(ValueError, match="'test_ridges' is registered twice"):
        terrain_kind("test_ridges")(Ridges)
    with pytest.raises(ValueError, match="'hills' is registered twice.*GaussianHillsTerrain"):
        terrain_kind("hills")(Ridges)
    with pytest.raises(TypeError, match="registers Terrain subclasses"):
        terrain_kind("test_not_a_terrain")(dict)
    with pytest.raises(TypeError, match=r"does not implement \['evaluate'\]"):
        terrain_kind("test_abstract")(type("Abstract", (Terrain,), {}))
    with pytest.raises(ValueError, match="identifier"):
        terrain_kind("my ridges.npy")
    assert TERRAIN_KINDS["hills"] is GaussianHillsTerrain
    assert not {"test_not_a_terrain", "test_abstract"} & set(TERRAIN_KINDS)
