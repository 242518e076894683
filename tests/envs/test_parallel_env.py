"""The ParallelEnv: PettingZoo's checkers on a spread of configs, and stricter checks."""

import importlib
import pickle

import gymnasium
import numpy as np
import pytest
from pettingzoo.test import max_cycles_test

import undulating_marl as um
from undulating_marl.core.rewards import REWARD_TERMS
from undulating_marl.core.terrain import GaussianHillsTerrain, HeightmapTerrain
from undulating_marl.envs import formation_v3
from undulating_marl.envs.wrappers import CostChannel, ReweightTerms, TeamReward
from undulating_marl.policies.policies import RandomPolicy, ScriptedPolicy
from undulating_marl.tools.checks import run_checks

CONFIGS = {
    "default": {},
    "discrete": {"action_type": "discrete"},
    "all_agents": {"controlled": "all"},
    "terraces": {"terrain": "terraces", "terrain_params": {"direction": 0.5}},
    "heightmap": {"terrain": HeightmapTerrain.from_terrain(GaussianHillsTerrain(), 65)},
    "mission": {"kind": "mission", "heightmap_patch": 3},
    "small": {"n_robots": 3, "formation": "wedge", "n_neighbours": 4},
}

WRAPPERS = {
    "reweight": lambda e: ReweightTerms(e, {"tilt": -2.0, "collision": -5.0}),
    "cost": lambda e: CostChannel(e, ("collision", "toppled")),
    "team": lambda e: TeamReward(e),
}


@pytest.mark.parametrize("name", sorted(CONFIGS))
def test_full_battery_on_config(name):
    # parallel_api_test, api_test(parallel_to_aec), seed_test via AEC, max_cycles_test,
    # render_test and our own checks (undulating_marl.tools.checks), all on this config.
    steps = 20_000 if name == "default" else 3_000
    report = run_checks(lambda **kw: um.parallel_env(**{**CONFIGS[name], **kw}), steps=steps)
    report.raise_if_failed()
    assert not [r for r in report.results if r.status == "skipped"], str(report)


@pytest.mark.parametrize("name", sorted(WRAPPERS))
def test_full_battery_on_wrapper(name):
    report = run_checks(lambda **kw: WRAPPERS[name](um.parallel_env(**kw)), steps=3_000)
    report.raise_if_failed()

#: A field steep enough that robots topple within a few dozen steps (stable starts exist).
STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


def test_max_cycles_on_the_module():
    max_cycles_test(formation_v3)


def _rollout(env, policy, steps, seed):
    obs, _ = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            obs, _ = env.reset()
        acts = policy(obs)
        obs, rew, term, trunc, info = env.step(acts)
        out.append((obs, rew, term, trunc))
    return out


def test_500_step_rollout_is_bit_identical():
    runs = []
    for _ in range(2):
        env = um.parallel_env(max_cycles=200)
        runs.append(_rollout(env, RandomPolicy(env, seed=1), 500, seed=3))
    for (o1, r1, t1, u1), (o2, r2, t2, u2) in zip(*runs, strict=True):
        assert r1 == r2 and t1 == t2 and u1 == u2
        assert o1.keys() == o2.keys()
        for k in o1:
            assert o1[k].tobytes() == o2[k].tobytes()


def test_random_steps_on_steep_field_stay_in_space():
    env = um.parallel_env(**STEEP, max_cycles=400, heightmap_patch=3, topple="penalty")
    pol = RandomPolicy(env, seed=0)
    obs, _ = env.reset(seed=0)
    space = env.observation_space("robot_1")
    seen_tilt = 0.0
    for _ in range(20_000 // env.config.n_robots):
        if not env.agents:
            obs, _ = env.reset()
        obs, rew, term, trunc, info = env.step(pol(obs))
        for a, o in obs.items():
            assert np.all(np.isfinite(o)) and space.contains(o), (a, o)
            assert np.isfinite(rew[a])
            seen_tilt = max(seen_tilt, o[7])
    assert seen_tilt > 0.2  # the field is steep enough to matter
    s = env.state()
    assert env.state_space.contains(s)


def test_malformed_actions_raise_before_any_change():
    env = um.parallel_env()
    env.reset(seed=0)
    before = env.world.robots.pos.copy()
    good = {a: np.zeros(2, np.float32) for a in env.agents}
    cases = [
        ({**good, "robot_1": np.array([np.nan, 0.0])}, "robot_1"),
        ({**good, "robot_2": np.array([np.inf, 0.0])}, "robot_2"),
        ({**good, "robot_3": np.zeros(3)}, "robot_3"),
        ({**good, "robot_99": np.zeros(2)}, "robot_99"),
        ({k: v for k, v in good.items() if k != "robot_4"}, "robot_4"),
    ]
    for acts, name in cases:
        with pytest.raises(ValueError, match=name):
            env.step(acts)
    np.testing.assert_array_equal(env.world.robots.pos, before)
    obs, *_ = env.step({a: np.array([5.0, -5.0]) for a in env.agents})  # clipped, fine
    assert int(env.world.steps[0]) == 1


def test_step_before_reset_and_after_end_raise():
    env = um.parallel_env(max_cycles=2)
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=0)
    for _ in range(2):
        env.step({a: np.zeros(2) for a in env.agents})
    assert env.agents == []
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_unknown_settings_and_bad_values_are_refused():
    with pytest.raises(ValueError, match="n_robtos"):
        um.parallel_env(n_robtos=5)
    with pytest.raises(ValueError, match="dt"):
        um.parallel_env(dt=0.0)
    with pytest.raises(ValueError, match="formation"):
        um.parallel_env(formation="hexagon")
    with pytest.raises(ValueError, match="allocation"):
        um.parallel_env(allocation="greedy")


def test_observations_never_share_memory_and_infos_have_terms():
    env = um.parallel_env()
    obs0, info0 = env.reset(seed=0)
    assert set(info0["robot_1"]["reward_terms"]) == set(REWARD_TERMS)
    obs1, rew, *_rest, info1 = env.step({a: np.ones(2) for a in env.agents})
    for a in obs0:
        assert not np.shares_memory(obs0[a], obs1[a])
        for b in obs1:
            if a != b:
                assert not np.shares_memory(obs1[a], obs1[b])
    assert set(info1["robot_1"]) == set(info0["robot_1"])
    terms = info1["robot_1"]["reward_terms"]
    w = env.config.reward_weights.as_dict()
    assert rew["robot_1"] == pytest.approx(sum(w[k] * terms[k] for k in w), rel=1e-5)
    assert all(isinstance(v, float) for v in rew.values())


def test_pickling_mid_episode_continues_identically():
    env = um.parallel_env(max_cycles=100)
    pol = RandomPolicy(env, seed=4)
    obs, _ = env.reset(seed=2)
    for _ in range(10):
        obs, *_ = env.step(pol(obs))
    clone = pickle.loads(pickle.dumps(env))
    acts = [pol(obs) for _ in range(20)]
    for a in acts:
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = clone.step(a)
        assert r1 == r2
        for k in o1:
            assert o1[k].tobytes() == o2[k].tobytes()


def test_scripted_policy_drives_the_env_to_the_formation_on_flat_ground():
    env = um.parallel_env(terrain="flat", max_cycles=400)
    pol = ScriptedPolicy(env, "paper_no_tilt")
    obs, _ = env.reset(seed=0)
    done_at = None
    for k in range(400):
        obs, rew, term, trunc, info = env.step(pol(obs))
        if not env.agents:
            done_at = k + 1
            assert all(term.values()) and not any(trunc.values())
            break
    assert done_at is not None and done_at < 300
    assert info["robot_1"]["P"] / 9 <= env.config.task.formation_tolerance


# ---------------------------------------------------------------- v1: defaults, starts, frames, limits
def test_bare_entry_points_give_the_default_scenario():
    from undulating_marl.core.world import EnvConfig
    from undulating_marl.envs.tasks import task_settings

    want = EnvConfig.from_settings(task_settings("paper_gather"))
    env = um.parallel_env()
    assert env.possible_agents == [f"robot_{i}" for i in range(1, 10)]
    assert env.config.max_cycles == 300 == want.max_cycles and env.config.controlled == want.controlled
    assert um.FormationVecEnv(2).agent_mask.sum() == 9
    g = gymnasium.make("UndulatingFormation-v3")
    assert g.action_space.shape == (18,)
    pytest.importorskip("stable_baselines3")
    from undulating_marl.envs.sb3 import SB3VecEnv

    assert SB3VecEnv(2).num_envs == 18


def test_retired_versions_raise_with_a_pointer():
    for old in ("formation_v0", "formation_v1", "formation_v2"):
        with pytest.raises(ImportError, match="formation_v3"):
            importlib.import_module(f"undulating_marl.envs.{old}")
    assert um.parallel_env().metadata["name"] == "formation_v3"
    with pytest.raises(gymnasium.error.DeprecatedEnv, match="UndulatingFormation-v3"):
        gymnasium.make("UndulatingFormation-v2")


def test_starts_are_stable_whatever_the_heading():
    from undulating_marl.core.robot import worst_margin

    env = um.parallel_env(**STEEP, start_spread=150.0)
    w = env.world
    for seed in range(5):
        env.reset(seed=seed)
        m = worst_margin(w.robots.grad[0].astype(np.float64), w.robot_cfg)
        assert (m >= env.config.start_margin).all(), m
    # the start square of a field this steep holds ground both stable and not
    xs = np.linspace(-75, 75, 101)
    gx, gy = np.meshgrid(xs, xs)
    _, hx, hy = w.terrain.evaluate(gx, gy)
    area = worst_margin(np.stack([hx, hy], -1), w.robot_cfg)
    assert (area < 0.3).mean() > 0.1 and (area >= 0.3).mean() > 0.1


def test_no_stable_ground_to_start_on_is_a_clear_error():
    env = um.parallel_env(terrain="slope", terrain_params={"slope_x": 0.9})  # 42 degrees everywhere
    with pytest.raises(ValueError, match="too steep to start on"):
        env.reset(seed=0)
    env = um.parallel_env(terrain="slope", terrain_params={"slope_x": 0.3}, start_margin=0.1)
    env.reset(seed=0)  # 17 degrees: stable enough when asked for little


def _dem(origin):
    from undulating_marl.core.terrain import ProceduralTerrain

    z = ProceduralTerrain(seed=2).heightmap.heights
    return {"terrain": z, "terrain_params": {"cell_size": 200.0 / 128, "origin": origin}}


def _trajectory(settings, steps=20, seed=0):
    env = um.parallel_env(max_cycles=steps, **settings)
    obs, _ = env.reset(seed=seed)
    out = []
    rng = np.random.default_rng(1)
    for _ in range(steps):
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: rng.uniform(-1, 1, 2).astype(np.float32) for a in env.agents})
        out.append((env.world.robots.pos[0].astype(np.float64) + env.world.origin, obs, rew))
    return out


def test_a_dem_far_from_the_origin_is_simulated_in_a_local_frame():
    # v0: float32 positions at (5e5, 4.5e6) were rounded to 0.5 m; robots drifted 1.5 m in 20 steps
    far = _trajectory(_dem((5e5, 4.5e6)))
    near = _trajectory(_dem((-100.0, -100.0)))
    for (pf, of, rf), (pn, on, rn) in zip(far, near, strict=True):
        np.testing.assert_allclose(pf - (5e5 + 100, 4.5e6 + 100), pn, atol=1e-9)  # same local numbers
        assert all(np.array_equal(of[a], on[a]) for a in of) and rf == rn
    ref = _trajectory({**_dem((5e5, 4.5e6)), "dtype": "float64"})
    err = max(np.abs(a[0] - b[0]).max() for a, b in zip(far, ref, strict=True))
    assert err < 0.01, err  # float32 stays within a centimetre of float64 at these coordinates
    env = um.parallel_env(kind="mission", **_dem((5e5, 4.5e6)), waypoints=[(5e5 + 120, 4.5e6 + 100)])
    assert env.world.origin == (5e5 + 100, 4.5e6 + 100)
    np.testing.assert_allclose(env.world.task_cfg.waypoints, [(20.0, 0.0)])


@pytest.mark.parametrize("field, value", [
    ("dt", 1e39), ("formation_spacing", 1e39), ("obs_scale", 1e39), ("start_spread", 1e39),
    ("dt", 1e-40), ("n_neighbours", 10**6), ("heightmap_patch", 10**4), ("substeps", 10**6),
    ("n_robots", 10**7), ("max_cycles", 2**63), ("start_margin", 1.0),
])
def test_settings_that_would_overflow_or_exhaust_memory_are_refused_by_name(field, value):
    with pytest.raises(ValueError, match=field):
        um.parallel_env(**{field: value})


@pytest.mark.parametrize("field", ["v_max", "omega_max", "wheel_speed_max", "body_radius"])
def test_robot_settings_that_would_overflow_are_refused(field):
    with pytest.raises(ValueError, match=field):
        um.parallel_env(robot={field: 1e39})


def test_reward_weights_that_would_overflow_are_refused():
    with pytest.raises(ValueError, match="tilt"):
        um.parallel_env(reward_weights={"tilt": 1e39})


def test_terrain_randomize_works_or_is_refused_at_construction():
    env = um.parallel_env(terrain="hills", terrain_params={"n_hills": 5}, terrain_randomize=True)
    env.reset(seed=0)
    first = env.world.terrain
    env.reset(seed=1)
    assert len(first.heights) == len(env.world.terrain.heights) == 5
    assert not np.array_equal(first.centers, env.world.terrain.centers)
    env = um.parallel_env(terrain="procedural", terrain_params={"steepness": 8.0}, terrain_randomize=True)
    env.reset(seed=4)
    assert env.world.terrain.steepness == 8.0
    with pytest.raises(ValueError, match="centers"):
        um.parallel_env(terrain="hills", terrain_params={"centers": [(0.0, 0.0)]}, terrain_randomize=True)
    with pytest.raises(ValueError, match="cannot be redrawn"):
        um.parallel_env(terrain=np.zeros((8, 8)), terrain_randomize=True)
    with pytest.raises(ValueError, match="cannot be redrawn"):
        um.parallel_env(terrain="flat", terrain_randomize=True)
    with pytest.raises(ValueError, match="seed"):
        um.parallel_env(terrain="procedural", terrain_params={"seed": 3}, terrain_randomize=True)
