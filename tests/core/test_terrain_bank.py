"""Terrain banks (one field per environment) and the named splits."""

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core import splits
from undulating_marl.core.terrain import HeightmapTerrain, ProceduralTerrain
from undulating_marl.core.terrain_bank import TerrainBank
from undulating_marl.envs.vector import FormationVecEnv


def _bank(k=5, seed=0):
    rng = np.random.default_rng(seed)
    return TerrainBank(heights=rng.normal(0, 2, (k, 20, 30)), cell_size=(7.0, 10.0), origin=(-100.0, -95.0),
                       difficulty=np.linspace(0, 1, k))


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_view_answers_each_environments_own_field_like_its_heightmap(dtype):
    bank = _bank()
    index = np.array([3, 0, 4, 3])
    view = bank.select(index)
    rng = np.random.default_rng(1)
    x = rng.uniform(-110, 110, (4, 7, 3)).astype(dtype)  # some outside: clamped like a heightmap
    y = rng.uniform(-100, 100, (4, 7, 3)).astype(dtype)
    got = view.evaluate(x, y)
    for b, k in enumerate(index):
        want = HeightmapTerrain(heights=bank.heights[k], cell_size=bank.cell_size, origin=bank.origin).evaluate(
            x[b], y[b])
        for g, w in zip(got, want, strict=True):
            assert g.dtype == dtype
            np.testing.assert_array_equal(g[b], w)
    # one environment (for_env): any shape, on that environment's field
    one = view.for_env(2)
    np.testing.assert_array_equal(one.height(x[0], y[0]), HeightmapTerrain(
        heights=bank.heights[4], cell_size=bank.cell_size, origin=bank.origin).height(x[0], y[0]))
    with pytest.raises(ValueError, match="first axis is the environment"):
        view.evaluate(x[:2], y[:2])
    with pytest.raises(ValueError, match=r"field indices must be in \[0, 5\)"):
        bank.select([5])


def test_a_range_of_environments_gets_the_view_of_their_fields():
    """for_envs: a bank's view cut to environments [start, stop) answers their fields, a
    shifted one keeps its shift; a terrain with one field for all is itself."""
    from undulating_marl.core.terrain import GaussianHillsTerrain, ShiftedTerrain

    bank = _bank()
    view = bank.select([3, 0, 4, 1, 2])
    part = view.for_envs(1, 4)
    assert part.index.tolist() == [0, 4, 1]
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-90, 90, (2, 3, 6))
    for g, w in zip(part.evaluate(x, y), bank.select([0, 4, 1]).evaluate(x, y), strict=True):
        np.testing.assert_array_equal(g, w)
    for start, stop in ((2, 2), (-1, 3), (3, 6)):
        with pytest.raises(ValueError, match=r"a bank view of 5 environments has no range"):
            view.for_envs(start, stop)
    shifted = ShiftedTerrain(view, (5.0, -3.0))
    cut = shifted.for_envs(1, 4)
    assert isinstance(cut, ShiftedTerrain) and cut.base.index.tolist() == [0, 4, 1]
    np.testing.assert_array_equal(cut.evaluate(x, y)[1], shifted.evaluate(
        np.concatenate([x[:1], x, x[:1]])[:5], np.concatenate([y[:1], y, y[:1]])[:5])[1][1:4])
    assert shifted.for_env(2).base.index.tolist() == [4]
    hills = GaussianHillsTerrain.random(np.random.default_rng(0))
    assert hills.for_envs(0, 3) is hills and ShiftedTerrain(hills, (1.0, 1.0)).for_envs(0, 3).base is hills


def test_bad_banks_are_named():
    with pytest.raises(ValueError, match=r"\(K, ny, nx\)"):
        TerrainBank(heights=np.zeros((4, 4)))
    with pytest.raises(ValueError, match="difficulty must lie in"):
        TerrainBank(heights=np.zeros((2, 4, 4)), difficulty=[0.0, 2.0])
    with pytest.raises(ValueError, match="names has 1 entries for 2 fields"):
        TerrainBank(heights=np.zeros((2, 4, 4)), names=["a"])


def test_every_environment_of_a_batch_holds_its_own_field_redrawn_at_its_own_reset():
    bank = _bank(k=6)
    vec = FormationVecEnv(12, terrain=bank, controlled="all", max_cycles=15, start_margin=0.05)
    obs, info = vec.reset(seed=3)
    first = vec.world.current.field.copy()
    assert len(set(first.tolist())) > 2 and (info["field"] == first).all()
    for b in range(12):  # each environment's robots stand on its own field
        z = HeightmapTerrain(heights=bank.heights[first[b]], cell_size=bank.cell_size,
                             origin=bank.origin).height(*(vec.world.robots.pos[b].astype(np.float64)
                                                                         + vec.world.origin).T)
        np.testing.assert_allclose(vec.world.robots.z[b], z, atol=1e-3)
    acts = np.zeros((12, 10, 2), np.float32)
    for _ in range(15):
        obs, _, _, _, info = vec.step(acts)
    assert info["_final"].all()  # all truncated and reset: new draws
    assert (vec.world.current.field != first).any()
    # pinned fields
    vec.reset(seed=0, options={"fields": np.arange(12) % 6})
    np.testing.assert_array_equal(vec.world.current.field, np.arange(12) % 6)
    with pytest.raises(ValueError, match="unknown reset option"):
        vec.reset(options={"field": 1})


def test_difficulty_knob_draws_only_fields_at_most_that_hard():
    bank = _bank(k=11)
    vec = FormationVecEnv(64, terrain=bank, terrain_params={"difficulty": 0.3}, start_margin=0.05)
    vec.reset(seed=0)
    assert bank.difficulty[vec.world.current.field].max() <= 0.3 + 1e-9
    vec.set_difficulty(1.0)
    vec.reset(seed=0)
    assert bank.difficulty[vec.world.current.field].max() > 0.5
    with pytest.raises(ValueError, match="difficulty"):
        vec.set_difficulty(1.5)
    with pytest.raises(ValueError, match="set_difficulty needs a terrain bank"):
        FormationVecEnv(2).set_difficulty(0.5)


def test_splits_are_disjoint_frozen_and_drivable():
    assert splits.TRAIN_SEEDS[1] <= splits.TEST_SEEDS[0]
    train = splits.split_bank("train", size=6, seed=2)
    seeds = [int(n.split("seed")[1].split("_")[0]) for n in train.names]
    assert all(splits.TRAIN_SEEDS[0] <= s < splits.TRAIN_SEEDS[1] for s in seeds)
    assert splits.split_bank("train", size=6, seed=3).names != train.names
    test = splits.split_bank("test", size=3)
    assert [n.split("_")[1] for n in test.names] == ["seed1000000", "seed1000001", "seed1000002"]
    # frozen: the first test field is ProceduralTerrain(seed=1000000) at difficulty 0, millimetre for millimetre
    want = ProceduralTerrain(seed=1_000_000, **splits.difficulty_params(0.0)).heightmap.heights
    np.testing.assert_array_equal(np.round(test.heights[0] * 1000), np.round(want * 1000))
    assert splits.fingerprint(test)[:16] == FROZEN_TEST3
    real = splits.split_bank("real")
    assert len(real) == 56 and max(real.bounds.size) == pytest.approx(200.0)
    # every axis alike: the cells keep the DEM's aspect (74.5 m by 92.8 m)
    assert real.cell_size[0] / real.cell_size[1] == pytest.approx(74.5 / 92.8, rel=0.01)
    slopes = [np.degrees(np.arctan(np.percentile(np.hypot(*np.gradient(h, *real.cell_size[::-1])), 99)))
              for h in real.heights]
    assert max(slopes) < 16.0  # flattened to 15 degrees at the 99th percentile (grid differences, a bit less)
    with pytest.raises(ValueError, match="unknown terrain split"):
        splits.split_bank("validation")
    with pytest.raises(ValueError, match="frozen"):
        splits.split_bank("test", seed=1)


#: sha256 prefix of the first three test fields (splits.fingerprint): a change is a new split version
FROZEN_TEST3 = "ba0c2524692cef65"


def test_splits_are_terrains_of_the_env_and_the_battery_passes():
    from undulating_marl.tools.checks import run_checks

    env = um.parallel_env(terrain="real", max_cycles=20)
    obs, infos = env.reset(seed=0, options={"field": 7})
    assert all(i["field"] == 7.0 for i in infos.values())
    with pytest.raises(ValueError, match=r"reset option 'field': field index 56 is outside \[0, 56\)"):
        env.reset(options={"field": 56})
    report = run_checks(lambda **kw: um.parallel_env(**{"terrain": "train", "terrain_params": {"size": 4}, **kw}),
                        steps=2_000)
    assert report.ok, report
    with pytest.raises(ValueError, match="terrain_params"):
        um.parallel_env(terrain="train", terrain_params={"steepness": 3})
    with pytest.raises(ValueError, match="a split such as terrain='train'"):
        um.parallel_env(terrain="test", terrain_randomize=True)


def test_the_scripted_controller_and_sb3_run_on_per_environment_terrain():
    from undulating_marl.envs.sb3 import SB3VecEnv
    from undulating_marl.policies.policies import ScriptedPolicy

    vec = FormationVecEnv(6, terrain="train", terrain_params={"size": 4}, max_cycles=30)
    vec.reset(seed=1)
    assert len(set(vec.world.current.field.tolist())) > 1
    policy = ScriptedPolicy(vec, "paper")
    for _ in range(30):
        _, rew, *_ = vec.step(policy.act_batch(vec.world))
        assert np.isfinite(rew).all()
    sb3 = SB3VecEnv(4, terrain="train", terrain_params={"size": 4, "difficulty": 0.5})
    obs = sb3.reset()
    sb3.env_method("set_difficulty", 1.0)
    assert sb3.vec.world.difficulty == 1.0
    for _ in range(5):
        obs, rew, done, infos = sb3.step(np.zeros((sb3.num_envs, 2), np.float32))
    assert obs.shape == (36, sb3.observation_space.shape[0]) and np.isfinite(obs).all()


def test_a_difficulty_range_with_no_field_is_refused_not_collapsed_to_one_field():
    """Before 0.9 the one field nearest the range went to every environment, whatever the
    seed (every real crop is 0.564: difficulty 0.2 gave field 0 to all)."""
    from undulating_marl.envs.vector import FormationVecEnv

    with pytest.raises(ValueError, match=r"no field of the terrain bank has a difficulty in \[0.0, 0.2\]"):
        FormationVecEnv(8, terrain="real", terrain_params={"difficulty": 0.2})
    v = FormationVecEnv(8, terrain="train", terrain_params={"difficulty": 0.9, "min_difficulty": 0.6})
    with pytest.raises(ValueError, match="below the config's min_difficulty 0.6"):
        v.set_difficulty(0.1)
    assert v.world.difficulty == 0.9  # unchanged by the refused call
    v.set_difficulty(0.7)
    _, info = v.reset(seed=3)
    fields = np.asarray(v.world.current.field)
    d = v.world.params.terrain.difficulty[fields]
    assert ((d >= 0.6 - 1e-12) & (d <= 0.7 + 1e-12)).all() and len(set(fields.tolist())) > 1
    bank = v.world.params.terrain
    with pytest.raises(ValueError, match="every environment would get the same field"):
        bank.choose(np.random.default_rng(0), 4, difficulty=0.302, min_difficulty=0.3)


@pytest.mark.parametrize("bad,message", [
    ([0.0, 1.7, 2.9], "must be integers, got 0.0"),
    ([0, 1, "2"], "must be integers, got '2'"),
    ([0, 1, True], "must be integers, got True"),
    ([0, 1, float("nan")], "must be integers, got nan"),
    ([0, 1, float("inf")], "must be integers, got inf"),
    ([0, 1, 2**63], "outside \\[0, 128\\)"),
    ([0, 1], "must hold 3 field index"),
])
def test_reset_field_options_take_integers_only_and_are_named(bad, message):
    """[0.0, 1.7, 2.9] gave fields [0, 1, 2] and strings and bools were taken; NaN, inf and
    2**63 raised unnamed errors."""
    vec = FormationVecEnv(3, terrain="train")
    with pytest.raises(ValueError, match=f"reset option 'fields'.*{message}|reset option 'fields' {message}"):
        vec.reset(seed=0, options={"fields": bad})
    env = um.parallel_env(terrain="train")
    if len(bad) == 3:
        with pytest.raises(ValueError, match="reset option 'field'"):
            env.reset(seed=0, options={"field": bad[2]})


def test_field_infos_are_integers_and_every_env_honours_its_options():
    import gymnasium

    env = um.parallel_env(terrain="train")
    _, infos = env.reset(seed=0, options={"field": np.int64(5)})
    assert all(type(i["field"]) is int and i["field"] == 5 for i in infos.values())
    vec = FormationVecEnv(2, terrain="train")
    _, info = vec.reset(seed=0, options={"fields": [3, 4]})
    assert info["field"].dtype == np.int64 and info["field"].tolist() == [3, 4]
    g = gymnasium.make("UndulatingFormation-v3", terrain="train")
    assert g.reset(seed=0, options={"field": 7})[1]["field"] == 7
    for opt, message in (({"field": 999}, "outside"), ({"bogus": 1}, "unknown reset option")):
        with pytest.raises(ValueError, match=message):
            g.reset(seed=0, options=opt)
    gv = gymnasium.make_vec("UndulatingFormation-v3", num_envs=2, terrain="train")
    assert gv.reset(seed=0, options={"fields": [3, 4]})[1]["field"].tolist() == [3, 4]
    with pytest.raises(ValueError, match="outside"):
        gv.reset(seed=0, options={"fields": [999, 0]})
    with pytest.raises(ValueError, match="single field"):
        gymnasium.make("UndulatingFormation-v3").reset(seed=0, options={"field": 1})


@pytest.mark.parametrize("bad,message", [
    ([[0, 1], [2]], "must be integers"), ([[0], [1]], "flat sequence"), (np.array([[0, 1]]), "flat sequence"),
    (np.ma.array([5, 1], mask=[True, False]), "masked entries"), (None, "a field index or a sequence"),
    ({0: 1, 1: 2}, "a field index or a sequence"),
])
def test_reset_field_options_of_odd_shapes_are_refused_by_name(bad, message):
    vec = FormationVecEnv(2, terrain="train")
    with pytest.raises(ValueError, match=f"reset option 'fields'.*{message}"):
        vec.reset(seed=0, options={"fields": bad})
    env = um.parallel_env(terrain="train")
    with pytest.raises(ValueError, match="reset option 'field'"):
        env.reset(seed=0, options={"field": [[1], [2, 3]]})


def test_reset_field_options_take_zero_d_integer_arrays_and_tensors():
    torch = pytest.importorskip("torch")
    env = um.parallel_env(terrain="train")
    for v in (np.array(3), torch.tensor(3), np.int32(3)):
        _, infos = env.reset(seed=0, options={"field": v})
        assert next(iter(infos.values()))["field"] == 3
    vec = FormationVecEnv(2, terrain="train")
    assert vec.reset(seed=0, options={"fields": [np.int8(3), torch.tensor(4)]})[1]["field"].tolist() == [3, 4]
