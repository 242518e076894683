"""Policies answer for the live agents only, through episodes in which robots topple."""

import os

import numpy as np
import pytest

import undulating_marl as um
from undulating_marl.envs.wrappers import BlackDeath
from undulating_marl.policies.policies import Policy, RandomPolicy, ScriptedPolicy
from undulating_marl.tools.evaluation import SHIPPED_MODEL
from undulating_marl.tools.measures import make_policy

#: Robots topple within a few dozen steps here (stable starts exist).
STEEP = {"terrain": "procedural", "terrain_params": {"seed": 3, "steepness": 40.0}}


def _drive(env, policy, seed=0):
    """Run one episode with env.step(policy(obs)); return (steps, steps on which an
    agent ended while its team drove on)."""
    obs, _ = env.reset(seed=seed)
    steps = early = 0
    for _ in range(env.unwrapped.config.max_cycles + 1):
        if not env.agents:
            break
        live = list(env.agents)
        actions = policy(obs)
        assert sorted(actions) == sorted(live)
        obs, _, term, trunc, _ = env.step(actions)
        steps += 1
        early += bool(env.agents and any(term[a] or trunc[a] for a in live))
    assert not env.agents, "the episode must end within max_cycles"
    return steps, early


def test_readme_quick_start_settings_run_to_the_end():
    # the README's quick start used to raise "action for agent(s) ['robot_2'] whose episode has ended"
    # at step 15 on the v0 default procedural field; a steep field reproduces that situation in v1
    env = um.parallel_env(kind="mission", **STEEP)
    steps, early = _drive(env, ScriptedPolicy(env, "paper"))
    assert early >= 1 and steps == env.config.max_cycles


@pytest.mark.parametrize("name", ["paper", "paper_no_tilt", "lookahead", "safe_lookahead", "random"])
def test_every_policy_answers_for_env_agents_only(name):
    env = um.parallel_env(**STEEP, max_cycles=120)
    _, early = _drive(env, make_policy(name, env, seed=1))
    assert early >= 1


@pytest.mark.skipif(not os.path.exists(SHIPPED_MODEL), reason="no shipped model")
def test_sb3_policy_answers_for_env_agents_only():
    pytest.importorskip("stable_baselines3")
    env = um.parallel_env(**STEEP, max_cycles=120)
    _, early = _drive(env, make_policy(SHIPPED_MODEL, env))
    assert early >= 1


def test_policy_answers_for_the_wrappers_agents():
    env = BlackDeath(um.parallel_env(**STEEP, max_cycles=80))
    pol = ScriptedPolicy(env, "paper")
    steps, _ = _drive(env, pol)
    assert steps == 80 and int(env.unwrapped.world.robots.toppled.sum()) > 0


def test_unbound_policy_answers_for_the_observation_keys():
    class Zero(Policy):
        def act(self, agents, observations):
            return {a: np.zeros(2, np.float32) for a in agents}

    assert set(Zero()({"a": 0, "b": 1})) == {"a", "b"}
    env = um.parallel_env(max_cycles=5)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="no observation for live agent"):
        Zero(env)({k: v for k, v in list(obs.items())[1:]})
    with pytest.raises(ValueError, match="needs an undulating_marl env"):
        ScriptedPolicy(object(), "paper")


def test_random_policy_is_seeded():
    env = um.parallel_env(max_cycles=5)
    obs, _ = env.reset(seed=0)
    a, b = RandomPolicy(env, seed=3)(obs), RandomPolicy(env, seed=3)(obs)
    assert all(np.array_equal(a[k], b[k]) for k in a)
