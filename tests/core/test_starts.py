"""Start poses: spaced, stable for every heading, reproducible, refused clearly, and drawn
exactly as the original one-by-one search drew them."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from undulating_marl.core.robot import RobotConfig, SimConfig, worst_margin
from undulating_marl.core.starts import sample_starts
from undulating_marl.core.terrain import (
    Bounds,
    FlatTerrain,
    GaussianHillsTerrain,
    ProceduralTerrain,
    SlopeTerrain,
)
from undulating_marl.core.terrain_bank import TerrainBank


def quadratic_starts(rng, count, n, terrain, robot, sim, start_spread, start_margin):
    """The search as it was before the grid (0.x): every candidate checked against every
    kept point, O(n^2) per team. Kept verbatim as the statement of what
    :func:`sample_starts` must draw, bit for bit (also timed by benchmarks/bench_starts.py)."""
    from undulating_marl.core.starts import stable_ground

    cx, cy = terrain.bounds.center
    half = 0.5 * min(start_spread, *terrain.bounds.size)
    min_d = 3.0 * robot.body_radius
    pos = np.empty((count, n, 2))
    psi = np.empty((count, n))
    unstable = 0
    whole = terrain
    for b in range(count):
        terrain = whole.for_env(b)
        pts: list[np.ndarray] = []
        for _ in range(1000 * n):
            p = rng.uniform(-half, half, 2) + (cx, cy)
            if all(np.hypot(*(p - q)) >= min_d for q in pts):
                pts.append(p)
                if len(pts) == n:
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
        psi[b] = rng.uniform(-np.pi, np.pi, n)
    return pos, psi


def _run(fn, seed, *args):
    """fn's result (or its ValueError's message) and the generator's state afterwards."""
    rng = np.random.default_rng(seed)
    try:
        out = fn(rng, *args)
    except ValueError as exc:
        out = str(exc)
    return out, rng.bit_generator.state


def _assert_same(seed, *args):
    got, got_state = _run(sample_starts, seed, *args)
    want, want_state = _run(quadratic_starts, seed, *args)
    if isinstance(want, str):
        assert got == want
    else:
        assert not isinstance(got, str), got
        np.testing.assert_array_equal(got[0], want[0])  # bit for bit, not approximately
        np.testing.assert_array_equal(got[1], want[1])
    assert got_state == want_state  # the same number of draws: what follows is unchanged too


def _assert_spaced_in_square(pos, terrain, robot, start_spread):
    min_d = 3.0 * robot.body_radius
    cx, cy = terrain.bounds.center
    half = 0.5 * min(start_spread, *terrain.bounds.size)
    for team in pos:
        assert np.isfinite(team).all()
        assert (np.abs(team - (cx, cy)) <= half).all()
        # every pair closer than the spacing (plus a hair) is found; there must be none
        close = cKDTree(team).query_pairs(min_d * (1 + 1e-9), output_type="ndarray")
        if len(close):
            d = np.hypot(*(team[close[:, 0]] - team[close[:, 1]]).T)
            assert d.min() >= min_d


def test_starts_are_spaced_stable_and_reproducible():
    terrain, rc, sim = ProceduralTerrain(seed=3, steepness=40.0), RobotConfig(), SimConfig()
    pos, psi = sample_starts(np.random.default_rng(5), 4, 10, terrain, rc, sim, 150.0, 0.3)
    assert pos.shape == (4, 10, 2) and psi.shape == (4, 10)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None], axis=-1) + np.eye(10) * 1e9
    assert d.min() >= 3.0 * rc.body_radius
    _, hx, hy = terrain.evaluate(pos[..., 0], pos[..., 1])
    assert (worst_margin(np.stack([hx, hy], -1), rc) >= 0.3).all()
    again = sample_starts(np.random.default_rng(5), 4, 10, terrain, rc, sim, 150.0, 0.3)
    np.testing.assert_array_equal(pos, again[0])
    one = sample_starts(np.random.default_rng(5), 1, 10, terrain, rc, sim, 150.0, 0.3)
    np.testing.assert_array_equal(one[0][0], pos[0])  # env 0 of a batch starts like a single env


def test_too_steep_or_too_small_is_a_clear_error():
    rc, sim = RobotConfig(), SimConfig()
    with pytest.raises(ValueError, match="too steep to start on"):
        sample_starts(np.random.default_rng(0), 1, 5, SlopeTerrain(slope_x=0.9), rc, sim, 60.0, 0.3)
    with pytest.raises(ValueError, match="raise start_spread"):
        sample_starts(np.random.default_rng(0), 1, 30, SlopeTerrain(slope_x=0.0), rc, sim, 6.0, 0.3)


# ---------------------------------------------------------------- the grid search draws as the old one did

FLAT = FlatTerrain()
HILLS = GaussianHillsTerrain.random(seed=0, n_hills=14)  # the env's default field
STEEP = ProceduralTerrain(seed=3, steepness=40.0)  # many draws unstable: drops and redraws


@pytest.mark.parametrize("n", [1, 2, 3, 5, 6, 10, 16, 32])
@pytest.mark.parametrize("terrain", [FLAT, HILLS, STEEP], ids=["flat", "hills", "steep"])
def test_default_team_sizes_start_exactly_as_before(terrain, n):
    """What the golden trajectories pin: the env's team sizes, its spreads, many seeds."""
    rc, sim = RobotConfig(), SimConfig()
    for seed in range(12):
        for spread in (60.0, 20.0 + 3 * n):
            _assert_same(seed, 2, n, terrain, rc, sim, spread, 0.3)


@pytest.mark.parametrize("n, spread, radius", [
    (100, 60.0, 1.0),  # dense: coverage 0.2, late draws mostly rejected
    (150, 60.0, 1.0),  # near jamming: most of the 1000 n candidates are rejected
    (300, 150.0, 1.0),
    (64, 1000.0, 1.0),  # a wide square: the grid is capped, cells far wider than the spacing
    (20, 10.0, 0.5),  # cells slightly wider than the spacing, several points a cell
    (12, 2.0, 1.0),  # a square narrower than the spacing: one cell
])
def test_larger_and_odd_teams_start_exactly_as_before(n, spread, radius):
    rc, sim = RobotConfig(body_radius=radius), SimConfig()
    for seed in range(3):
        for terrain in (HILLS, STEEP):
            _assert_same(seed, 2, n, terrain, rc, sim, spread, 0.3)


def test_failures_fail_as_before():
    rc, sim = RobotConfig(), SimConfig()
    for seed in range(2):
        _assert_same(seed, 1, 12, SlopeTerrain(slope_x=0.0), rc, sim, 6.0, 0.3)  # no room: 9 points a cell
        _assert_same(seed, 1, 5, SlopeTerrain(slope_x=0.9), rc, sim, 60.0, 0.3)  # no stable ground
        _assert_same(seed, 3, 8, STEEP, rc, sim, 150.0, 0.95)  # stable ground too rare
    for seed in range(3):  # one cell 5.9 m wide: seed 1 fits 5 robots in it (more than a cell's first 4 slots)
        _assert_same(seed, 1, 5, FLAT, rc, sim, 5.9, 0.3)


def test_the_rule_at_exactly_the_spacing_is_np_hypot():
    """Squared distances within rounding of the spacing's square go to ``np.hypot``, as
    the old search decided every pair."""
    from undulating_marl.core.starts import _Grid

    grid = _Grid((0.0, 0.0), 30.0, 3.0, 10)
    q = np.array([10.0, 10.0])
    grid.add(*q.tolist(), int(grid.cell_of(q[None])[0]))
    down = np.nextafter(13.0, 0.0)  # one step nearer q than 3 m
    cand = np.array([(13.0, 10.0), (down, 10.0), (10.0, 7.0), q + (3.0, 3.0) / np.sqrt(2.0), (11.8, 12.4),
                     (np.nextafter(11.8, 0.0), 12.4), (8.2, np.nextafter(12.4, 99.0)), (8.2, np.nextafter(12.4, 0.0))])
    cells = grid.cell_of(cand)
    assert not grid.surely_near(cand, cells).any()  # all within rounding: left to the rule
    for p, cell in zip(cand, cells.tolist(), strict=True):
        assert grid.near(p, *p.tolist(), cell) == bool(np.hypot(*(p - q)) < 3.0)
    assert [grid.near(p, *p.tolist(), c) for p, c in zip(cand[:2], cells[:2].tolist(), strict=True)] == [False, True]


def test_bank_envs_and_float64_start_exactly_as_before():
    fields = [ProceduralTerrain(seed=s, steepness=k).heightmap.heights for s, k in ((3, 40.0), (4, 10.0), (5, 30.0))]
    view = TerrainBank(heights=np.stack(fields), cell_size=200 / 128, origin=(-100.0, -100.0)).select([2, 0, 1, 0])
    for sim in (SimConfig(), SimConfig(dtype="float64")):
        for seed in range(4):
            _assert_same(seed, 4, 10, view, RobotConfig(), sim, 100.0, 0.3)


def test_a_reset_env_starts_exactly_as_before(monkeypatch):
    """Through the env: the golden configurations' starts, old search against new."""
    import undulating_marl as um
    from undulating_marl.core import step as step_mod

    settings = [{}, {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}},
                {"n_robots": 6, "terrain": "sinusoid", "formation": "wedge"},
                {"n_robots": 32, "formation": "grid", "start_spread": 80.0}]
    for kw in settings:
        env = um.parallel_env(**kw)
        env.reset(seed=2024)
        new = env.world.robots.pos.copy()
        calls: list[int] = []
        with monkeypatch.context() as m:
            m.setattr(step_mod, "sample_starts", lambda *a, calls=calls: calls.append(1) or quadratic_starts(*a))
            env.reset(seed=2024)
            old = env.world.robots.pos.copy()
        assert calls  # the reset did go through the old search
        np.testing.assert_array_equal(new, old)


# ---------------------------------------------------------------- large teams

@pytest.mark.parametrize("n, terrain, spread, radius", [
    (1500, HILLS, 200.0, 1.0),  # the env's default field, as wide as it goes
    (1500, STEEP, 200.0, 1.0),  # with unstable ground dropped and redrawn
    (5000, FlatTerrain(bounds=Bounds(-250.0, 250.0, -250.0, 250.0)), 500.0, 1.0),
    (5000, HILLS, 200.0, 0.5),
])
def test_large_teams_are_spaced_inside_the_square_and_stable(n, terrain, spread, radius):
    rc, sim = RobotConfig(body_radius=radius), SimConfig()
    pos, psi = sample_starts(np.random.default_rng(1), 2, n, terrain, rc, sim, spread, 0.3)
    assert pos.shape == (2, n, 2) and psi.shape == (2, n)
    assert (np.abs(psi) <= np.pi).all()
    _assert_spaced_in_square(pos, terrain, rc, spread)
    _, hx, hy = terrain.evaluate(pos[..., 0].astype(np.float32), pos[..., 1].astype(np.float32))
    assert (worst_margin(np.stack([hx, hy], -1).astype(np.float64), rc) >= 0.3).all()
    again = sample_starts(np.random.default_rng(1), 1, n, terrain, rc, sim, spread, 0.3)
    np.testing.assert_array_equal(again[0][0], pos[0])


def test_a_large_team_that_cannot_fit_is_a_clear_error():
    rc, sim = RobotConfig(), SimConfig()
    with pytest.raises(ValueError, match=r"cannot place 4000 robots 3.0 m apart in a 200.0 m square: raise start_spread"):
        sample_starts(np.random.default_rng(0), 1, 4000, FlatTerrain(), rc, sim, 200.0, 0.3)


# ---------------------------------------------------------------- bad input

@pytest.mark.parametrize("change, name", [
    ({"rng": np.random.RandomState(0)}, "sample_starts.rng"),
    ({"rng": 0}, "sample_starts.rng"),
    ({"count": -1}, "sample_starts.count"),
    ({"count": 1.0}, "sample_starts.count"),
    ({"n": -3}, "sample_starts.n"),
    ({"n": 2.5}, "sample_starts.n"),
    ({"n": True}, "sample_starts.n"),
    ({"terrain": "flat"}, "sample_starts.terrain"),
    ({"start_spread": 0.0}, "sample_starts.start_spread"),
    ({"start_spread": -5.0}, "sample_starts.start_spread"),
    ({"start_spread": float("nan")}, "sample_starts.start_spread"),
    ({"start_spread": float("inf")}, "sample_starts.start_spread"),
    ({"start_margin": float("nan")}, "sample_starts.start_margin"),
    ({"start_margin": "0.3"}, "sample_starts.start_margin"),
])
def test_bad_input_is_refused_by_name(change, name):
    args = {"rng": np.random.default_rng(0), "count": 1, "n": 4, "terrain": FLAT, "robot": RobotConfig(),
            "sim": SimConfig(), "start_spread": 60.0, "start_margin": 0.3, **change}
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        sample_starts(**args)


def test_empty_batches_and_teams_are_empty():
    rc, sim = RobotConfig(), SimConfig()
    pos, psi = sample_starts(np.random.default_rng(0), 0, 10, FLAT, rc, sim, 60.0, 0.3)
    assert pos.shape == (0, 10, 2) and psi.shape == (0, 10)
    pos, psi = sample_starts(np.random.default_rng(0), 2, 0, FLAT, rc, sim, 60.0, 0.3)
    assert pos.shape == (2, 0, 2) and psi.shape == (2, 0)
