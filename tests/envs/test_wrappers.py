"""Reward wrappers: reweighting, cost channel, team reward, stacking, bad input."""

import pickle

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.core.rewards import REWARD_TERMS
from undulating_marl.envs.wrappers import CostChannel, ReweightTerms, TeamReward
from undulating_marl.policies.policies import RandomPolicy


def _steps(env, n=40, seed=0):
    pol = RandomPolicy(env, seed=seed)
    obs, info0 = env.reset(seed=seed)
    out = []
    for _ in range(n):
        if not env.agents:
            break
        obs, rew, term, trunc, info = env.step(pol(obs))
        out.append((rew, info))
    return info0, out


def test_reweight_changes_only_the_named_terms():
    base = um.parallel_env(max_cycles=50)
    env = ReweightTerms(um.parallel_env(max_cycles=50), {"tilt": -3.0, "progress": 0.0})
    w = {**base.reward_weights, "tilt": -3.0, "progress": 0.0}
    assert env.reward_weights == w
    _, plain = _steps(base)
    _, shaped = _steps(env)
    for (_r0, i0), (r1, i1) in zip(plain, shaped, strict=True):
        assert i0["robot_1"]["reward_terms"] == i1["robot_1"]["reward_terms"]  # the env is untouched
        for a in r1:
            t = i1[a]["reward_terms"]
            assert r1[a] == pytest.approx(sum(w[k] * t[k] for k in REWARD_TERMS), abs=1e-9)
            assert isinstance(r1[a], float)


def test_cost_channel_moves_terms_out_of_the_reward():
    env = CostChannel(um.parallel_env(max_cycles=60, start_spread=8.0, n_robots=4, formation="wedge",
                                      controlled="all"),
                      ("collision",), cost_weights={"collision": 2.0})
    info0, out = _steps(env, 60)
    assert info0["robot_1"]["cost"] == 0.0 and info0["robot_1"]["costs"] == {"collision": 0.0}
    w = env.unwrapped.reward_weights
    seen = 0.0
    for rew, info in out:
        for a, r in rew.items():
            t = info[a]["reward_terms"]
            assert info[a]["cost"] == pytest.approx(2.0 * t["collision"])
            assert r == pytest.approx(sum(w[k] * t[k] for k in REWARD_TERMS if k != "collision"), abs=1e-5)
            seen += info[a]["cost"]
    assert seen > 0  # robots started 8 m apart do collide
    assert env.reward_weights["collision"] == 0.0


def test_team_reward_is_the_mean_and_keeps_the_individual_one():
    env = TeamReward(um.parallel_env(max_cycles=30, controlled="all"))
    info0, out = _steps(env, 30)
    assert info0["robot_0"]["individual_reward"] == 0.0
    for rew, info in out:
        own = [info[a]["individual_reward"] for a in rew]
        assert len(set(rew.values())) == 1
        assert next(iter(rew.values())) == pytest.approx(np.mean(own))
    assert env.reward_weights is None
    s = TeamReward(um.parallel_env(max_cycles=5, controlled="all"), "sum")
    _, out = _steps(s, 3)
    rew, info = out[0]
    assert rew["robot_0"] == pytest.approx(sum(i["individual_reward"] for i in info.values()))


def test_wrappers_stack_pickle_and_refuse_bad_input():
    env = TeamReward(CostChannel(ReweightTerms(um.parallel_env(max_cycles=20), {"tilt": -1.0})))
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})
    clone = pickle.loads(pickle.dumps(env))
    acts = {a: np.ones(2) for a in env.agents}
    assert env.step(acts)[1] == clone.step(acts)[1]
    assert env.unwrapped is env.env.env.env
    with pytest.raises(ValueError, match="tlit"):
        ReweightTerms(um.parallel_env(), {"tlit": -1.0})
    with pytest.raises(ValueError, match="finite"):
        ReweightTerms(um.parallel_env(), {"tilt": float("nan")})
    with pytest.raises(ValueError, match="subset"):
        CostChannel(um.parallel_env(), ("collisions",))
    with pytest.raises(ValueError, match="mode"):
        TeamReward(um.parallel_env(), "max")
    with pytest.raises(ValueError, match="TeamReward"):
        ReweightTerms(TeamReward(um.parallel_env()), {"tilt": -1.0})
    with pytest.raises(ValueError, match="ParallelEnv"):
        TeamReward("not an env")


STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


def test_black_death_keeps_finished_agents_until_the_team_ends():
    from undulating_marl.envs.wrappers import BlackDeath

    env = BlackDeath(um.parallel_env(**STEEP, max_cycles=60))
    obs, _ = env.reset(seed=0)
    pol = RandomPolicy(env, seed=2)
    base = env.unwrapped
    for k in range(60):  # noqa: B007 - k is read after the loop
        assert env.agents == env.possible_agents
        dead_before = [a for a in env.possible_agents if a not in base.agents]
        obs, rew, term, trunc, info = env.step(pol(obs))
        if env.agents:
            assert not any(term.values()) and not any(trunc.values())
        for a in dead_before:
            assert rew[a] == 0.0 and not obs[a].any()
    assert k == 59 and env.agents == []
    toppled = base.world.robots.toppled[0]
    assert toppled.any(), "the field must topple someone for this test to mean anything"
    for a in env.possible_agents:
        i = int(a.split("_")[1])
        assert term[a] == bool(toppled[i]) and trunc[a] == (not toppled[i])
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_supersuit_vector_converters_run_through_topples_with_black_death():
    ss = pytest.importorskip("supersuit")
    from undulating_marl.envs.wrappers import BlackDeath

    vec = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(BlackDeath(um.parallel_env(**STEEP, max_cycles=40))),
                                2, num_cpus=0, base_class="stable_baselines3")
    vec.reset()
    rng = np.random.default_rng(0)
    done = 0
    for _ in range(100):
        obs, rew, dones, _ = vec.step(rng.uniform(-1, 1, (vec.num_envs, 2)).astype(np.float32))
        done += int(dones.sum())
    assert np.isfinite(obs).all() and done >= 2 * 18  # two episode ends of both envs


def test_supersuit_black_death_still_breaks_at_the_episode_end():
    # SuperSuit 3.11's black_death_v3 tests `terminations & truncations` (meaning "or"), so it never sees the
    # end and steps the finished env. If this starts failing, SuperSuit fixed it: update the README's note.
    ss = pytest.importorskip("supersuit")
    env = ss.black_death_v3(um.parallel_env(max_cycles=5))
    env.reset(seed=0)
    with pytest.raises(RuntimeError, match="reset"):
        for _ in range(6):
            env.step({a: np.zeros(2, np.float32) for a in env.agents})
